//! The plant's true state for recording: [`Telemetry`], one sample per tick.
//!
//! This is for the recorder (the trace's `x..` and `u..` columns and the observer error). The
//! controller must never subscribe to it: the control law is output feedback, and a controller
//! that read x would no longer be the controller of the paper. Publishing telemetry is optional
//! for an external plant ([`DESCRIPTOR_FLAG_TELEMETRY`](crate::plant_to_controller::DESCRIPTOR_FLAG_TELEMETRY)).

use iceoryx2::prelude::ZeroCopySend;

use crate::{MAX_INPUTS, MAX_STATES, SampleError, check_count, check_finite, check_flags};

/// The values at t_k of tick k: x before the plant advances, v the command the plant holds over
/// [t_k, t_{k+1}], and u = DZ(v) (service
/// [`ServiceNames::telemetry`](crate::ServiceNames::telemetry)).
///
/// iceoryx2 type name `fuzzloop/Telemetry`, 424 bytes, alignment 8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fuzzloop/Telemetry")]
#[repr(C)]
pub struct Telemetry {
    /// The plant's run id, as in its [`PlantOutput`](crate::PlantOutput)s.
    pub run_id: u64,
    /// The tick index k.
    pub seq: u64,
    /// Plant time t_k = k·T in seconds.
    pub t_plant_s: f64,
    /// How many entries of `x` are valid, 0..=[`MAX_STATES`] (the descriptor's `n_states`).
    pub n_states: u32,
    /// How many entries of `v` and `u` are valid, 1..=[`MAX_INPUTS`].
    pub n_inputs: u32,
    /// `TELEMETRY_FLAG_*` bits.
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// True states in subsystem order: x_{1,1}..x_{1,m_1}, x_{2,1}.., as the descriptor's
    /// `state_orders` say.
    pub x: [f64; MAX_STATES],
    /// The command the plant applies over [t_k, t_{k+1}] (the answer to sample k, or the held
    /// previous one when it was late, or the safe command).
    pub v: [f64; MAX_INPUTS],
    /// The plant input u = DZ(v) after the dead zone.
    pub u: [f64; MAX_INPUTS],
}

/// [`Telemetry::flags`]: the command that answers this tick was late; the previous one is held.
pub const TELEMETRY_FLAG_HELD: u32 = 1 << 0;
/// [`Telemetry::flags`]: the plant applies its safe command.
pub const TELEMETRY_FLAG_SAFE: u32 = 1 << 1;
/// Every flag bit [`Telemetry::flags`] defines in this protocol version.
pub const TELEMETRY_FLAGS_KNOWN: u32 = TELEMETRY_FLAG_HELD | TELEMETRY_FLAG_SAFE;

impl Telemetry {
    /// The valid states, `&x[..n_states]` (empty when out of range).
    pub fn states(&self) -> &[f64] {
        self.x.get(..self.n_states as usize).unwrap_or(&[])
    }

    /// The valid applied commands, `&v[..n_inputs]` (empty when out of range).
    pub fn commands(&self) -> &[f64] {
        self.v.get(..self.n_inputs as usize).unwrap_or(&[])
    }

    /// The valid plant inputs, `&u[..n_inputs]` (empty when out of range).
    pub fn inputs(&self) -> &[f64] {
        self.u.get(..self.n_inputs as usize).unwrap_or(&[])
    }

    /// Rejects a sample with a count out of range, a non-finite t, x, v or u, an unknown flag
    /// bit, or a non-zero reserved field.
    pub fn check(&self) -> Result<(), SampleError> {
        check_count("n_states", self.n_states, 0, MAX_STATES)?;
        check_count("n_inputs", self.n_inputs, 1, MAX_INPUTS)?;
        check_flags("flags", self.flags, TELEMETRY_FLAGS_KNOWN)?;
        if self.reserved != 0 {
            return Err(SampleError::Invalid {
                field: "reserved",
                reason: "must be zero",
            });
        }
        check_finite("t_plant_s", &[self.t_plant_s])?;
        check_finite("x", self.states())?;
        check_finite("v", self.commands())?;
        check_finite("u", self.inputs())
    }
}

const _: () = assert!(size_of::<Telemetry>() == 424);
const _: () = assert!(align_of::<Telemetry>() == 8);
const _: () = assert!(core::mem::offset_of!(Telemetry, run_id) == 0);
const _: () = assert!(core::mem::offset_of!(Telemetry, seq) == 8);
const _: () = assert!(core::mem::offset_of!(Telemetry, t_plant_s) == 16);
const _: () = assert!(core::mem::offset_of!(Telemetry, n_states) == 24);
const _: () = assert!(core::mem::offset_of!(Telemetry, n_inputs) == 28);
const _: () = assert!(core::mem::offset_of!(Telemetry, flags) == 32);
const _: () = assert!(core::mem::offset_of!(Telemetry, reserved) == 36);
const _: () = assert!(core::mem::offset_of!(Telemetry, x) == 40);
const _: () = assert!(core::mem::offset_of!(Telemetry, v) == 296);
const _: () = assert!(core::mem::offset_of!(Telemetry, u) == 360);

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry() -> Telemetry {
        let mut t = Telemetry {
            n_states: 4,
            n_inputs: 2,
            flags: TELEMETRY_FLAG_HELD,
            ..Default::default()
        };
        t.x[4] = f64::NAN; // past n_states: ignored
        t
    }

    #[test]
    fn telemetry_check() {
        assert_eq!(telemetry().check(), Ok(()));
        assert_eq!(telemetry().states().len(), 4);
        let mut t = telemetry();
        t.u[1] = f64::NAN;
        assert_eq!(
            t.check(),
            Err(SampleError::NonFinite {
                field: "u",
                index: 1
            })
        );
        let mut t = telemetry();
        t.n_states = 33;
        assert!(matches!(
            t.check(),
            Err(SampleError::CountOutOfRange {
                field: "n_states",
                ..
            })
        ));
        let mut t = telemetry();
        t.reserved = 1;
        assert!(matches!(
            t.check(),
            Err(SampleError::Invalid {
                field: "reserved",
                ..
            })
        ));
    }
}
