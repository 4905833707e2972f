//! fuzzloop's wire contract: what the plant and the controller exchange over iceoryx2, and nothing
//! else.
//!
//! Every sample is a `#[repr(C)]` struct of fixed-size integers and `f64`, with fixed maximum
//! dimensions ([`MAX_OUTPUTS`], [`MAX_INPUTS`], [`MAX_STATES`]) and a count field, and derives
//! iceoryx2's [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend) with an explicit
//! `#[type_name("fuzzloop/...")]`, so that a plant written in C, C++ or Python can open the same
//! services. `PROTOCOL.md` beside this crate is the normative description (byte layouts, timing,
//! handshake, safe state); a unit test keeps its layout tables equal to the compiled structs.
//!
//! The modules are named by direction:
//! - [`plant_to_controller`]: [`PlantOutput`] (y_k and the command applied over the tick before,
//!   every tick) and [`PlantDescriptor`] (handshake, with the safe rule).
//! - [`controller_to_plant`]: [`Command`] (v_k, every tick) and [`ControllerHello`] (handshake reply).
//! - [`plant_to_recorder`]: [`Telemetry`], the plant's true state. The controller never subscribes
//!   to it: the control law is output feedback.
//! - [`services`]: the service names derived from a loop name, and the service settings that both
//!   sides must use.
//! - [`handshake`]: the descriptor check both sides apply, and its one-line mismatch message.
//! - [`sequence`]: the pure echo/sequence rules that classify a received sample.
//!
//! Nothing here touches IPC at run time: the checks are pure functions of a sample, so the
//! daemons can reject a bad sample before it reaches the controller's state or the plant's
//! integrator.

pub mod controller_to_plant;
pub mod handshake;
mod name;
pub mod plant_to_controller;
pub mod plant_to_recorder;
pub mod sequence;
pub mod services;

#[cfg(test)]
mod doc_sync;

pub use controller_to_plant::{Command, ControllerHello};
pub use handshake::{Expected, Mismatch};
pub use name::{NameError, decode_name, encode_name};
pub use plant_to_controller::{
    AppliedCommand, AppliedKind, PlantDescriptor, PlantOutput, SafeRule,
};
pub use plant_to_recorder::Telemetry;
pub use sequence::{CommandMatch, OutputMatch};
pub use services::{LoopNameError, ServiceNames};

/// The protocol version. A plant announces it in [`PlantDescriptor::protocol_version`]; a
/// controller refuses any other value. Bump it whenever a layout or a rule in `PROTOCOL.md`
/// changes. The layouts of [`PlantDescriptor`] and [`ControllerHello`] never change, so that a
/// version mismatch can always be reported.
///
/// Version 2: every [`PlantOutput`] says what the plant applied over the tick before it
/// (`applied_*`, type name `fuzzloop/PlantOutput2`), and the descriptor announces the safe rule
/// ([`PlantDescriptor::safe_rule`]).
pub const PROTOCOL_VERSION: u32 = 2;

/// The largest number of plant outputs y (and of subsystems) a sample can carry.
pub const MAX_OUTPUTS: usize = 8;
/// The largest number of plant inputs v (commands) a sample can carry.
pub const MAX_INPUTS: usize = 8;
/// The largest number of true plant states x a [`Telemetry`] sample can carry.
pub const MAX_STATES: usize = 32;
/// The size in bytes of a NUL-padded UTF-8 plant name ([`PlantDescriptor::plant_name`]).
pub const PLANT_NAME_LEN: usize = 32;
/// The size in bytes of a NUL-padded UTF-8 signal name ([`PlantDescriptor::signal_names`]).
pub const SIGNAL_NAME_LEN: usize = 16;
/// The number of signal names in a descriptor: the outputs first, then the inputs.
pub const MAX_SIGNALS: usize = MAX_OUTPUTS + MAX_INPUTS;

/// Why a received sample was rejected. A rejected sample is counted and never applied (issue 6):
/// none of its values may reach the controller's state or the plant's integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SampleError {
    /// A float field holds NaN or ±inf.
    #[error("{field}[{index}] is not finite")]
    NonFinite {
        /// The field's name as in `PROTOCOL.md`.
        field: &'static str,
        /// The element index (0 for a scalar field).
        index: usize,
    },
    /// A count field is outside its allowed range.
    #[error("{field} = {value} is outside {min}..={max}")]
    CountOutOfRange {
        /// The count field's name as in `PROTOCOL.md`.
        field: &'static str,
        /// The value received.
        value: u32,
        /// The smallest allowed value.
        min: u32,
        /// The largest allowed value.
        max: u32,
    },
    /// A flag bit that this protocol version does not define is set.
    #[error("{field} has unknown bits {bits:#x}")]
    UnknownFlags {
        /// The flags field's name.
        field: &'static str,
        /// The unknown bits.
        bits: u32,
    },
    /// A field that must hold a particular value (a reserved field, a period) does not.
    #[error("{field} is invalid: {reason}")]
    Invalid {
        /// The field's name.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// Checks that `values` are all finite, naming the first one that is not.
pub(crate) fn check_finite(field: &'static str, values: &[f64]) -> Result<(), SampleError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(SampleError::NonFinite { field, index }),
        None => Ok(()),
    }
}

/// Checks that `value` is in `min..=max`.
pub(crate) fn check_count(
    field: &'static str,
    value: u32,
    min: u32,
    max: usize,
) -> Result<(), SampleError> {
    // MAX_* are small consts; the cast cannot truncate.
    let max = max as u32;
    if value < min || value > max {
        Err(SampleError::CountOutOfRange {
            field,
            value,
            min,
            max,
        })
    } else {
        Ok(())
    }
}

/// Checks that `flags` has no bit outside `known`.
pub(crate) fn check_flags(field: &'static str, flags: u32, known: u32) -> Result<(), SampleError> {
    let bits = flags & !known;
    if bits != 0 {
        Err(SampleError::UnknownFlags { field, bits })
    } else {
        Ok(())
    }
}
