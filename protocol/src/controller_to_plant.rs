//! Samples the controller publishes for the plant: the command [`Command`] that answers each
//! [`PlantOutput`](crate::PlantOutput), and the handshake reply [`ControllerHello`].
//!
//! The command is kept small on purpose: the controller's estimate x̂ is recorded by the
//! controller itself, not sent to the plant.

use iceoryx2::prelude::ZeroCopySend;

use crate::{MAX_INPUTS, SampleError, check_count, check_finite, check_flags};

/// v_k, the controller's answer to the [`PlantOutput`](crate::PlantOutput) with the same `run_id`
/// and `seq` (service [`ServiceNames::command`](crate::ServiceNames::command)).
///
/// iceoryx2 type name `fuzzloop/Command`, 112 bytes, alignment 8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fuzzloop/Command")]
#[repr(C)]
pub struct Command {
    /// Echo of [`PlantOutput::run_id`](crate::PlantOutput::run_id).
    pub run_id: u64,
    /// Echo of [`PlantOutput::seq`](crate::PlantOutput::seq): the tick k this command answers.
    pub seq: u64,
    /// CLOCK_MONOTONIC in ns when the controller received y_k.
    pub t_recv_ns: u64,
    /// CLOCK_MONOTONIC in ns when the controller published this command.
    pub t_pub_ns: u64,
    /// How long the controller's step took, in ns.
    pub compute_ns: u64,
    /// How many entries of `v` are valid, 1..=[`MAX_INPUTS`].
    pub n_inputs: u32,
    /// `COMMAND_FLAG_*` bits.
    pub flags: u32,
    /// The commands v_1..v_n (before the plant's dead zone); entries past `n_inputs` are ignored.
    pub v: [f64; MAX_INPUTS],
}

/// [`Command::flags`]: the controller's adaptation is frozen (it lost the plant and has not yet
/// resumed normal adaptation). Informational.
pub const COMMAND_FLAG_FROZEN: u32 = 1 << 0;
/// [`Command::flags`]: the controller stops after this command (a clean shutdown). The plant
/// applies its safe command from the next tick on, without waiting for its watchdog.
pub const COMMAND_FLAG_LAST: u32 = 1 << 1;
/// Every flag bit [`Command::flags`] defines in this protocol version.
pub const COMMAND_FLAGS_KNOWN: u32 = COMMAND_FLAG_FROZEN | COMMAND_FLAG_LAST;

impl Command {
    /// The valid commands, `&v[..n_inputs]` (empty when `n_inputs` is out of range).
    pub fn inputs(&self) -> &[f64] {
        self.v.get(..self.n_inputs as usize).unwrap_or(&[])
    }

    /// Rejects a command that must never be applied: `n_inputs` outside 1..=[`MAX_INPUTS`], a
    /// non-finite v_j (j < n_inputs), or an unknown flag bit. The echo rules (run id, sequence)
    /// are [`crate::sequence::classify_command`]'s job.
    pub fn check(&self) -> Result<(), SampleError> {
        check_count("n_inputs", self.n_inputs, 1, MAX_INPUTS)?;
        check_flags("flags", self.flags, COMMAND_FLAGS_KNOWN)?;
        check_finite("v", self.inputs())
    }
}

/// The controller's reply to a [`PlantDescriptor`](crate::PlantDescriptor): accepted or refused,
/// with the reasons (service [`ServiceNames::hello`](crate::ServiceNames::hello)). The plant
/// starts ticking only after an accepted hello that echoes its `run_id`.
///
/// Its layout never changes between protocol versions. iceoryx2 type name
/// `fuzzloop/ControllerHello`, 64 bytes, alignment 8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fuzzloop/ControllerHello")]
#[repr(C)]
pub struct ControllerHello {
    /// The controller's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub protocol_version: u32,
    /// [`HELLO_ACCEPTED`] or [`HELLO_REFUSED`].
    pub status: u32,
    /// Echo of the [`PlantDescriptor::run_id`](crate::PlantDescriptor::run_id) this answers.
    pub run_id: u64,
    /// A random u64 drawn when the controller starts: tells a restarted controller apart.
    pub controller_id: u64,
    /// The period T the controller's config expects, in ns.
    pub period_ns: u64,
    /// The number of outputs the controller's config expects.
    pub n_outputs: u32,
    /// The number of inputs the controller's config expects.
    pub n_inputs: u32,
    /// `MISMATCH_*` bits of [`crate::Mismatch`]; 0 when accepted.
    pub mismatch: u32,
    /// Reserved, zero in protocol version 1.
    pub flags: u32,
    /// Reserved, zero in protocol version 1.
    pub reserved: [u32; 4],
}

/// [`ControllerHello::status`]: the controller accepts the descriptor; the loop may start.
pub const HELLO_ACCEPTED: u32 = 0;
/// [`ControllerHello::status`]: the controller refuses the descriptor (see `mismatch`); the
/// loop does not start.
pub const HELLO_REFUSED: u32 = 1;

impl ControllerHello {
    /// True when this hello accepts the descriptor with `run_id`.
    pub fn accepts(&self, run_id: u64) -> bool {
        self.status == HELLO_ACCEPTED && self.run_id == run_id && self.mismatch == 0
    }
}

// Compile-time layout: these are the numbers in PROTOCOL.md.
const _: () = assert!(size_of::<Command>() == 112);
const _: () = assert!(align_of::<Command>() == 8);
const _: () = assert!(core::mem::offset_of!(Command, run_id) == 0);
const _: () = assert!(core::mem::offset_of!(Command, seq) == 8);
const _: () = assert!(core::mem::offset_of!(Command, t_recv_ns) == 16);
const _: () = assert!(core::mem::offset_of!(Command, t_pub_ns) == 24);
const _: () = assert!(core::mem::offset_of!(Command, compute_ns) == 32);
const _: () = assert!(core::mem::offset_of!(Command, n_inputs) == 40);
const _: () = assert!(core::mem::offset_of!(Command, flags) == 44);
const _: () = assert!(core::mem::offset_of!(Command, v) == 48);

const _: () = assert!(size_of::<ControllerHello>() == 64);
const _: () = assert!(align_of::<ControllerHello>() == 8);
const _: () = assert!(core::mem::offset_of!(ControllerHello, protocol_version) == 0);
const _: () = assert!(core::mem::offset_of!(ControllerHello, status) == 4);
const _: () = assert!(core::mem::offset_of!(ControllerHello, run_id) == 8);
const _: () = assert!(core::mem::offset_of!(ControllerHello, controller_id) == 16);
const _: () = assert!(core::mem::offset_of!(ControllerHello, period_ns) == 24);
const _: () = assert!(core::mem::offset_of!(ControllerHello, n_outputs) == 32);
const _: () = assert!(core::mem::offset_of!(ControllerHello, n_inputs) == 36);
const _: () = assert!(core::mem::offset_of!(ControllerHello, mismatch) == 40);
const _: () = assert!(core::mem::offset_of!(ControllerHello, flags) == 44);
const _: () = assert!(core::mem::offset_of!(ControllerHello, reserved) == 48);

#[cfg(test)]
mod tests {
    use super::*;

    fn command() -> Command {
        Command {
            run_id: 7,
            seq: 3,
            n_inputs: 1,
            v: [0.5, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn command_check_accepts_valid_and_ignores_tail() {
        assert_eq!(command().check(), Ok(()));
        assert_eq!(command().inputs(), &[0.5]);
    }

    #[test]
    fn command_check_rejects_bad_samples() {
        let mut c = command();
        c.v[0] = f64::NEG_INFINITY;
        assert_eq!(
            c.check(),
            Err(SampleError::NonFinite {
                field: "v",
                index: 0
            })
        );
        let mut c = command();
        c.n_inputs = 9;
        assert!(matches!(
            c.check(),
            Err(SampleError::CountOutOfRange {
                field: "n_inputs",
                value: 9,
                ..
            })
        ));
        let mut c = command();
        c.flags = COMMAND_FLAG_LAST | 1 << 8;
        assert_eq!(
            c.check(),
            Err(SampleError::UnknownFlags {
                field: "flags",
                bits: 1 << 8
            })
        );
    }

    #[test]
    fn hello_accepts_only_its_run() {
        let h = ControllerHello {
            run_id: 5,
            ..Default::default()
        };
        assert!(h.accepts(5));
        assert!(!h.accepts(6));
        let refused = ControllerHello {
            status: HELLO_REFUSED,
            ..h
        };
        assert!(!refused.accepts(5));
    }
}
