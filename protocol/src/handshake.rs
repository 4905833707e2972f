//! The handshake rule, written once for both sides: the controller compares the plant's
//! [`PlantDescriptor`] with its own config ([`check_descriptor`]) and answers with a
//! [`ControllerHello`] ([`hello`]); the plant turns a refusal back into the same one-line message
//! ([`Mismatch::from_hello`]). A mismatch is refused and the loop does not start.
//!
//! The order of the checks matters: the protocol version first (the rest of a descriptor from
//! another version means nothing), then the dimensions and the period, then the descriptor's own
//! consistency ([`PlantDescriptor::check`]).

use core::fmt;

use crate::controller_to_plant::{HELLO_ACCEPTED, HELLO_REFUSED};
use crate::{ControllerHello, PROTOCOL_VERSION, PlantDescriptor, SampleError};

/// What one side expects of the loop: the values the two sides must agree on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expected {
    /// The protocol version.
    pub protocol_version: u32,
    /// The number of outputs y.
    pub n_outputs: u32,
    /// The number of inputs v.
    pub n_inputs: u32,
    /// The period T in ns.
    pub period_ns: u64,
}

impl Expected {
    /// This build's [`PROTOCOL_VERSION`] with the given dimensions and period.
    pub fn new(n_outputs: u32, n_inputs: u32, period_ns: u64) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            n_outputs,
            n_inputs,
            period_ns,
        }
    }

    /// What a plant's descriptor announces.
    pub fn of_descriptor(d: &PlantDescriptor) -> Self {
        Self {
            protocol_version: d.protocol_version,
            n_outputs: d.n_outputs,
            n_inputs: d.n_inputs,
            period_ns: d.period_ns,
        }
    }

    /// What a controller's hello says it expects.
    pub fn of_hello(h: &ControllerHello) -> Self {
        Self {
            protocol_version: h.protocol_version,
            n_outputs: h.n_outputs,
            n_inputs: h.n_inputs,
            period_ns: h.period_ns,
        }
    }
}

/// [`Mismatch::bits`]: the protocol versions differ.
pub const MISMATCH_VERSION: u32 = 1 << 0;
/// [`Mismatch::bits`]: the numbers of outputs differ.
pub const MISMATCH_OUTPUTS: u32 = 1 << 1;
/// [`Mismatch::bits`]: the numbers of inputs differ.
pub const MISMATCH_INPUTS: u32 = 1 << 2;
/// [`Mismatch::bits`]: the periods differ.
pub const MISMATCH_PERIOD: u32 = 1 << 3;
/// [`Mismatch::bits`]: the descriptor fails [`PlantDescriptor::check`].
pub const MISMATCH_INVALID: u32 = 1 << 4;

/// A refused handshake: which values differ, and both sides' values, for one clear message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// `MISMATCH_*` bits, never 0.
    pub bits: u32,
    /// What the plant announced.
    pub plant: Expected,
    /// What the controller expects.
    pub controller: Expected,
    /// Why the descriptor is invalid, when `bits` has [`MISMATCH_INVALID`] and the controller
    /// made the check (a plant rebuilding the message from a hello does not know it).
    pub invalid: Option<SampleError>,
}

impl Mismatch {
    /// The plant's side: the mismatch a refused `hello` reports about the plant's own descriptor
    /// `d`. `None` when the hello accepts `d`, or answers another run.
    pub fn from_hello(hello: &ControllerHello, d: &PlantDescriptor) -> Option<Self> {
        if hello.run_id != d.run_id || hello.accepts(d.run_id) {
            return None;
        }
        Some(Self {
            // A refused hello with no bits (a foreign controller's bug) still refuses.
            bits: if hello.mismatch == 0 {
                MISMATCH_INVALID
            } else {
                hello.mismatch
            },
            plant: Expected::of_descriptor(d),
            controller: Expected::of_hello(hello),
            invalid: None,
        })
    }
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (p, c) = (&self.plant, &self.controller);
        write!(f, "protocol mismatch, the loop does not start:")?;
        let mut sep = " ";
        if self.bits & MISMATCH_VERSION != 0 {
            write!(
                f,
                "{sep}protocol version: plant {}, controller {}",
                p.protocol_version, c.protocol_version
            )?;
            // Which side is behind, and what to do, in the same words on both sides.
            let (old, new) = if p.protocol_version < c.protocol_version {
                ("plant", c.protocol_version)
            } else {
                ("controller", p.protocol_version)
            };
            write!(
                f,
                " (the {old} speaks protocol v{}; update it to v{new}: see PROTOCOL.md)",
                p.protocol_version.min(c.protocol_version)
            )?;
            sep = "; ";
        }
        if self.bits & MISMATCH_OUTPUTS != 0 {
            write!(
                f,
                "{sep}outputs: plant {}, controller {}",
                p.n_outputs, c.n_outputs
            )?;
            sep = "; ";
        }
        if self.bits & MISMATCH_INPUTS != 0 {
            write!(
                f,
                "{sep}inputs: plant {}, controller {}",
                p.n_inputs, c.n_inputs
            )?;
            sep = "; ";
        }
        if self.bits & MISMATCH_PERIOD != 0 {
            write!(
                f,
                "{sep}period: plant {} ns, controller {} ns",
                p.period_ns, c.period_ns
            )?;
            sep = "; ";
        }
        if self.bits & MISMATCH_INVALID != 0 {
            match &self.invalid {
                Some(e) => write!(f, "{sep}invalid descriptor: {e}")?,
                None => write!(f, "{sep}invalid descriptor")?,
            }
        }
        Ok(())
    }
}

impl core::error::Error for Mismatch {}

/// The controller's side: compares the plant's descriptor `d` with what the controller's config
/// `expected` says. A different version is reported alone; otherwise every differing value is
/// reported, and an inconsistent descriptor last.
pub fn check_descriptor(d: &PlantDescriptor, expected: &Expected) -> Result<(), Mismatch> {
    let plant = Expected::of_descriptor(d);
    let mismatch = |bits, invalid| Mismatch {
        bits,
        plant,
        controller: *expected,
        invalid,
    };
    if plant.protocol_version != expected.protocol_version {
        return Err(mismatch(MISMATCH_VERSION, None));
    }
    let mut bits = 0;
    if plant.n_outputs != expected.n_outputs {
        bits |= MISMATCH_OUTPUTS;
    }
    if plant.n_inputs != expected.n_inputs {
        bits |= MISMATCH_INPUTS;
    }
    if plant.period_ns != expected.period_ns {
        bits |= MISMATCH_PERIOD;
    }
    let invalid = d.check().err();
    if invalid.is_some() {
        bits |= MISMATCH_INVALID;
    }
    if bits == 0 {
        Ok(())
    } else {
        Err(mismatch(bits, invalid))
    }
}

/// The controller's reply to `d`: accepted when `result` is `Ok`, refused with the mismatch bits
/// otherwise. The hello always carries the controller's own expectations.
pub fn hello(
    d: &PlantDescriptor,
    expected: &Expected,
    controller_id: u64,
    result: &Result<(), Mismatch>,
) -> ControllerHello {
    let (status, mismatch) = match result {
        Ok(()) => (HELLO_ACCEPTED, 0),
        Err(m) => (HELLO_REFUSED, m.bits),
    };
    ControllerHello {
        protocol_version: expected.protocol_version,
        status,
        run_id: d.run_id,
        controller_id,
        period_ns: expected.period_ns,
        n_outputs: expected.n_outputs,
        n_inputs: expected.n_inputs,
        mismatch,
        flags: 0,
        reserved: [0; 4],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant_to_controller::tests::descriptor;

    const EXPECTED: Expected = Expected {
        protocol_version: PROTOCOL_VERSION,
        n_outputs: 2,
        n_inputs: 2,
        period_ns: 1_000_000,
    };

    #[test]
    fn matching_descriptor_is_accepted_and_the_hello_says_so() {
        let d = descriptor();
        let r = check_descriptor(&d, &EXPECTED);
        assert_eq!(r, Ok(()));
        let h = hello(&d, &EXPECTED, 99, &r);
        assert!(h.accepts(d.run_id));
        assert_eq!(Mismatch::from_hello(&h, &d), None);
    }

    #[test]
    fn wrong_version_is_reported_alone() {
        let mut d = descriptor();
        d.protocol_version = PROTOCOL_VERSION + 1;
        d.n_outputs = 0; // meaningless under another version: not reported
        let m = check_descriptor(&d, &EXPECTED).unwrap_err();
        assert_eq!(m.bits, MISMATCH_VERSION);
        assert_eq!(
            m.to_string(),
            format!(
                "protocol mismatch, the loop does not start: protocol version: plant {}, controller {} (the controller speaks protocol v{}; update it to v{}: see PROTOCOL.md)",
                PROTOCOL_VERSION + 1,
                PROTOCOL_VERSION,
                PROTOCOL_VERSION,
                PROTOCOL_VERSION + 1
            )
        );
    }

    #[test]
    fn a_v1_plant_is_told_to_update() {
        let mut d = descriptor();
        d.protocol_version = 1;
        let m = check_descriptor(&d, &EXPECTED).unwrap_err();
        assert_eq!(
            m.to_string(),
            "protocol mismatch, the loop does not start: protocol version: plant 1, controller 2 (the plant speaks protocol v1; update it to v2: see PROTOCOL.md)"
        );
        // The plant rebuilds the same line from the refusing hello.
        let h = hello(&d, &EXPECTED, 1, &Err(m));
        assert_eq!(Mismatch::from_hello(&h, &d), Some(m));
    }

    #[test]
    fn wrong_dimensions_and_period_are_each_named() {
        let mut d = descriptor();
        d.n_outputs = 1;
        d.state_orders[1] = 0;
        d.n_states = 2;
        let m = check_descriptor(&d, &EXPECTED).unwrap_err();
        assert_eq!(m.bits, MISMATCH_OUTPUTS);
        assert!(m.to_string().ends_with("outputs: plant 1, controller 2"));

        let mut d = descriptor();
        d.n_inputs = 3;
        assert_eq!(
            check_descriptor(&d, &EXPECTED).unwrap_err().bits,
            MISMATCH_INPUTS
        );

        let mut d = descriptor();
        d.period_ns = 500_000;
        d.command_budget_ns = 250_000;
        let m = check_descriptor(&d, &EXPECTED).unwrap_err();
        assert_eq!(m.bits, MISMATCH_PERIOD);
        assert!(
            m.to_string()
                .ends_with("period: plant 500000 ns, controller 1000000 ns")
        );
    }

    #[test]
    fn the_plant_rebuilds_the_controllers_message_from_the_hello() {
        let mut d = descriptor();
        d.period_ns = 2_000_000;
        let r = check_descriptor(&d, &EXPECTED);
        let m = r.unwrap_err();
        let h = hello(&d, &EXPECTED, 1, &r);
        assert!(!h.accepts(d.run_id));
        assert_eq!(Mismatch::from_hello(&h, &d), Some(m));
        // A hello for another run says nothing about this plant.
        let other = ControllerHello { run_id: 1, ..h };
        assert_eq!(Mismatch::from_hello(&other, &d), None);
    }

    #[test]
    fn inconsistent_descriptor_is_refused() {
        let mut d = descriptor();
        d.state_orders[0] = 5;
        let m = check_descriptor(&d, &EXPECTED).unwrap_err();
        assert_eq!(m.bits, MISMATCH_INVALID);
        assert!(m.to_string().contains("invalid descriptor: state_orders"));
    }
}
