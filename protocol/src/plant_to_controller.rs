//! Samples the plant publishes for the controller: the measurement [`PlantOutput`] every tick, and
//! the handshake [`PlantDescriptor`] when it starts.
//!
//! The plant owns the clock. At each deadline t_k = start + k·T it publishes y_k in a
//! [`PlantOutput`] with `seq = k`; the controller answers with a
//! [`Command`](crate::Command) that echoes `run_id` and `seq`.

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    MAX_INPUTS, MAX_OUTPUTS, MAX_SIGNALS, MAX_STATES, PLANT_NAME_LEN, SIGNAL_NAME_LEN, SampleError,
    check_count, check_finite, check_flags, decode_name,
};

/// y_k, published by the plant at the tick's deadline t_k (service
/// [`ServiceNames::plant_output`](crate::ServiceNames::plant_output)), with what the plant
/// applied over the tick before it, [t_{k-1}, t_k] (protocol version 2).
///
/// iceoryx2 type name `fuzzloop/PlantOutput2` (version 1's `fuzzloop/PlantOutput` had 112 bytes
/// and no `applied_*` fields: a v1 peer cannot open the v2 service by mistake), 200 bytes,
/// alignment 8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fuzzloop/PlantOutput2")]
#[repr(C)]
pub struct PlantOutput {
    /// A random u64 drawn when the plant starts: tells a restarted plant from the old one.
    pub run_id: u64,
    /// The tick index k, from 0, +1 per tick, never reused within a run.
    pub seq: u64,
    /// Plant time t_k = k·T in seconds.
    pub t_plant_s: f64,
    /// CLOCK_MONOTONIC in ns when the plant published this sample.
    pub t_pub_ns: u64,
    /// The tick's deadline t_k on CLOCK_MONOTONIC in ns (when y_k was due). The command that
    /// answers this sample is due at `deadline_ns + PlantDescriptor::command_budget_ns`.
    pub deadline_ns: u64,
    /// How many entries of `y` are valid, 1..=[`MAX_OUTPUTS`].
    pub n_outputs: u32,
    /// `OUTPUT_FLAG_*` bits.
    pub flags: u32,
    /// The outputs y_1..y_n; entries past `n_outputs` are ignored.
    pub y: [f64; MAX_OUTPUTS],
    /// The `seq` of the command applied over tick k − 1 (the sample it answered):
    /// [`NO_SEQ`] when no command of the controller's was applied (`applied_kind` none or safe).
    pub applied_seq: u64,
    /// The tick at which the current run of ticks without a fresh command began (the first tick
    /// of the held-or-safe episode that tick k − 1 belongs to); [`NO_TICK`] when `applied_kind`
    /// is new, and for k = 0.
    pub episode_start: u64,
    /// How many entries of `applied_v` are valid, 1..=[`MAX_INPUTS`] (the descriptor's `n_inputs`).
    pub n_inputs: u32,
    /// `APPLIED_*`: what the plant applied over tick k − 1.
    pub applied_kind: u32,
    /// The command v the plant applied over [t_{k-1}, t_k], before its dead zone; entries past
    /// `n_inputs` are ignored. All zero for k = 0.
    pub applied_v: [f64; MAX_INPUTS],
}

/// [`PlantOutput::applied_seq`]: no command of the controller's was applied over the tick.
pub const NO_SEQ: u64 = u64::MAX;
/// [`PlantOutput::episode_start`]: no held-or-safe episode (the tick's command was new, or k = 0).
pub const NO_TICK: u64 = u64::MAX;

/// [`PlantOutput::applied_kind`]: no command had been applied yet (v = 0; e.g. sample 0, or
/// ticks before the controller's first answer).
pub const APPLIED_NONE: u32 = 0;
/// [`PlantOutput::applied_kind`]: a fresh valid command answered tick k − 1 in time and was applied.
pub const APPLIED_NEW: u32 = 1;
/// [`PlantOutput::applied_kind`]: no valid command came in time for tick k − 1 (or the plant
/// skipped the tick, an overrun): an older command was held.
pub const APPLIED_HELD: u32 = 2;
/// [`PlantOutput::applied_kind`]: the plant was in its safe state and applied its safe command
/// ([`PlantDescriptor::safe_rule`]).
pub const APPLIED_SAFE: u32 = 3;

/// What the plant applied over one tick, decoded from a [`PlantOutput`]'s `applied_*` fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppliedKind {
    /// No command yet: v = 0 ([`APPLIED_NONE`]).
    None,
    /// A fresh command for that tick ([`APPLIED_NEW`]).
    New,
    /// An older command, held ([`APPLIED_HELD`]).
    Held,
    /// The safe command ([`APPLIED_SAFE`]).
    Safe,
}

impl AppliedKind {
    /// The kind of an `applied_kind` code; `None` for a code this version does not define.
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            APPLIED_NONE => AppliedKind::None,
            APPLIED_NEW => AppliedKind::New,
            APPLIED_HELD => AppliedKind::Held,
            APPLIED_SAFE => AppliedKind::Safe,
            _ => return None,
        })
    }

    /// The `applied_kind` code.
    pub fn code(self) -> u32 {
        match self {
            AppliedKind::None => APPLIED_NONE,
            AppliedKind::New => APPLIED_NEW,
            AppliedKind::Held => APPLIED_HELD,
            AppliedKind::Safe => APPLIED_SAFE,
        }
    }

    /// `none`, `new`, `held` or `safe`.
    pub fn label(self) -> &'static str {
        match self {
            AppliedKind::None => "none",
            AppliedKind::New => "new",
            AppliedKind::Held => "held",
            AppliedKind::Safe => "safe",
        }
    }
}

/// The command a plant applied over one tick, as plain values ([`PlantOutput::applied`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedCommand {
    /// v before the dead zone; entries past the sample's `n_inputs` are zero.
    pub v: [f64; MAX_INPUTS],
    /// The seq of the controller's command that was applied (new or held); `None` for none and
    /// safe.
    pub seq: Option<u64>,
    /// New, held, safe or none.
    pub kind: AppliedKind,
    /// The first tick of the held-or-safe episode; `None` when the command was new (or k = 0).
    pub episode_start: Option<u64>,
}

impl Default for AppliedCommand {
    /// Nothing applied yet.
    fn default() -> Self {
        AppliedCommand {
            v: [0.0; MAX_INPUTS],
            seq: None,
            kind: AppliedKind::None,
            episode_start: None,
        }
    }
}

/// [`PlantOutput::flags`]: lockstep mode. The plant waits for this sample's command with no
/// deadline, and its watchdog is off.
pub const OUTPUT_FLAG_LOCKSTEP: u32 = 1 << 0;
/// [`PlantOutput::flags`]: the plant is in its safe state (it applies the safe command because no
/// valid command answered for K ticks).
pub const OUTPUT_FLAG_SAFE_STATE: u32 = 1 << 1;
/// [`PlantOutput::flags`]: the plant stops after this tick (a clean shutdown, not a fault).
pub const OUTPUT_FLAG_LAST: u32 = 1 << 2;
/// Every flag bit [`PlantOutput::flags`] defines in this protocol version.
pub const OUTPUT_FLAGS_KNOWN: u32 =
    OUTPUT_FLAG_LOCKSTEP | OUTPUT_FLAG_SAFE_STATE | OUTPUT_FLAG_LAST;

impl PlantOutput {
    /// The valid outputs, `&y[..n_outputs]` (empty when `n_outputs` is out of range).
    pub fn outputs(&self) -> &[f64] {
        self.y.get(..self.n_outputs as usize).unwrap_or(&[])
    }

    /// The valid applied commands, `&applied_v[..n_inputs]` (empty when `n_inputs` is out of
    /// range).
    pub fn applied_inputs(&self) -> &[f64] {
        self.applied_v.get(..self.n_inputs as usize).unwrap_or(&[])
    }

    /// What the plant applied over tick k − 1, decoded; `None` for an unknown `applied_kind`
    /// (which [`check`](Self::check) rejects). The seq is kept only for new and held, the
    /// episode's start only for none, held and safe.
    pub fn applied(&self) -> Option<AppliedCommand> {
        let kind = AppliedKind::from_code(self.applied_kind)?;
        let mut v = [0.0; MAX_INPUTS];
        let a = self.applied_inputs();
        v[..a.len()].copy_from_slice(a);
        let seq = (matches!(kind, AppliedKind::New | AppliedKind::Held)
            && self.applied_seq != NO_SEQ)
            .then_some(self.applied_seq);
        let episode_start = (kind != AppliedKind::New && self.episode_start != NO_TICK)
            .then_some(self.episode_start);
        Some(AppliedCommand {
            v,
            seq,
            kind,
            episode_start,
        })
    }

    /// Writes `a` into the `applied_*` fields (`n_inputs` is the caller's).
    pub fn set_applied(&mut self, a: &AppliedCommand) {
        self.applied_v = a.v;
        self.applied_seq = a.seq.unwrap_or(NO_SEQ);
        self.applied_kind = a.kind.code();
        self.episode_start = a.episode_start.unwrap_or(NO_TICK);
    }

    /// Rejects a sample that must never be applied: `n_outputs` outside 1..=[`MAX_OUTPUTS`],
    /// `n_inputs` outside 1..=[`MAX_INPUTS`], a non-finite `t_plant_s`, y_i (i < n_outputs) or
    /// applied v_j (j < n_inputs), an unknown flag bit or `applied_kind`, or a new or held
    /// command without its seq.
    pub fn check(&self) -> Result<(), SampleError> {
        check_count("n_outputs", self.n_outputs, 1, MAX_OUTPUTS)?;
        check_count("n_inputs", self.n_inputs, 1, MAX_INPUTS)?;
        check_flags("flags", self.flags, OUTPUT_FLAGS_KNOWN)?;
        check_finite("t_plant_s", &[self.t_plant_s])?;
        check_finite("y", self.outputs())?;
        check_finite("applied_v", self.applied_inputs())?;
        match self.applied_kind {
            APPLIED_NONE | APPLIED_SAFE => Ok(()),
            APPLIED_NEW | APPLIED_HELD if self.applied_seq == NO_SEQ => Err(SampleError::Invalid {
                field: "applied_seq",
                reason: "a new or held command needs its seq",
            }),
            APPLIED_NEW | APPLIED_HELD => Ok(()),
            _ => Err(SampleError::Invalid {
                field: "applied_kind",
                reason: "unknown kind (0 none, 1 new, 2 held, 3 safe)",
            }),
        }
    }
}

/// The plant's announcement, published once when it starts and again every
/// [`DESCRIPTOR_RESEND_PERIOD_MS`](crate::services::DESCRIPTOR_RESEND_PERIOD_MS) until a
/// controller accepts it (service [`ServiceNames::descriptor`](crate::ServiceNames::descriptor)).
///
/// Its layout never changes between protocol versions, so that a version mismatch can always be
/// read and reported. iceoryx2 type name `fuzzloop/PlantDescriptor`, 400 bytes, alignment 8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fuzzloop/PlantDescriptor")]
#[repr(C)]
pub struct PlantDescriptor {
    /// The plant's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    pub protocol_version: u32,
    /// `DESCRIPTOR_FLAG_*` bits.
    pub flags: u32,
    /// The run id this plant puts in every [`PlantOutput`] of this run.
    pub run_id: u64,
    /// The tick period T in ns.
    pub period_ns: u64,
    /// How long after t_k the plant waits for the command that answers sample k, in ns
    /// (a configured fraction of T, < T). Ignored in lockstep.
    pub command_budget_ns: u64,
    /// Number of outputs y, 1..=[`MAX_OUTPUTS`].
    pub n_outputs: u32,
    /// Number of inputs v, 1..=[`MAX_INPUTS`].
    pub n_inputs: u32,
    /// Number of true states in [`Telemetry`](crate::Telemetry), 0..=[`MAX_STATES`]; the sum of
    /// `state_orders[..n_outputs]`. 0 when the plant publishes no telemetry.
    pub n_states: u32,
    /// The plant's watchdog K: after this many ticks without a valid command it applies the safe
    /// command. 0 = off (lockstep).
    pub watchdog_ticks: u32,
    /// The order m_i of subsystem i (its number of states), i < n_outputs; 0 past n_outputs, and
    /// all 0 when the plant publishes no telemetry.
    pub state_orders: [u32; MAX_OUTPUTS],
    /// The plant's name, NUL-padded UTF-8.
    pub plant_name: [u8; PLANT_NAME_LEN],
    /// Signal names, NUL-padded UTF-8: entry i < n_outputs names output y_i; entry
    /// `MAX_OUTPUTS + j`, j < n_inputs, names input v_j. Unused entries are all zero.
    pub signal_names: [[u8; SIGNAL_NAME_LEN]; MAX_SIGNALS],
    /// The plant's safe command (`SAFE_RULE_*`, since protocol version 2; version 1 wrote 0,
    /// which reads as zero): what it applies from the K-th tick without a valid command on.
    pub safe_rule: u32,
    /// With [`SAFE_RULE_RAMP`]: the ramp's length R in ticks, ≥ 1; 0 otherwise.
    pub safe_ramp_ticks: u32,
    /// Reserved, zero.
    pub reserved: [u32; 6],
}

/// [`PlantDescriptor::safe_rule`]: the safe command is v = 0.
pub const SAFE_RULE_ZERO: u32 = 0;
/// [`PlantDescriptor::safe_rule`]: the safe command ramps from the held command v0 to 0 over R =
/// `safe_ramp_ticks` ticks: at the j-th safe tick (j = 1 at the tick the watchdog trips),
/// v = v0·max(0, 1 − j/R).
pub const SAFE_RULE_RAMP: u32 = 1;

/// The safe command a plant announces ([`PlantDescriptor::safe_rule`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeRule {
    /// v = 0.
    Zero,
    /// v0·max(0, 1 − j/R) at the j-th safe tick, v0 the command held when the safe state began.
    Ramp {
        /// R, ≥ 1.
        ticks: u32,
    },
}

impl SafeRule {
    /// The safe command at the j-th safe tick (j ≥ 1) for each held value `v0`, into `v`.
    pub fn command(&self, j: u64, v0: &[f64], v: &mut [f64]) {
        match *self {
            SafeRule::Zero => v.fill(0.0),
            SafeRule::Ramp { ticks } => {
                let f = (1.0 - j as f64 / f64::from(ticks.max(1))).max(0.0);
                for (v, v0) in v.iter_mut().zip(v0) {
                    *v = v0 * f;
                }
            }
        }
    }

    /// The rule of a `loop.safe_command`-like choice: a ramp of `ramp_s` seconds at period
    /// `period_s` lasts R = round(ramp_s / period_s) ticks, at least 1.
    pub fn ramp_of(ramp_s: f64, period_s: f64) -> Self {
        let r = (ramp_s / period_s).round().clamp(1.0, f64::from(u32::MAX));
        SafeRule::Ramp { ticks: r as u32 }
    }
}

/// [`PlantDescriptor::flags`]: the plant publishes [`Telemetry`](crate::Telemetry) every tick.
pub const DESCRIPTOR_FLAG_TELEMETRY: u32 = 1 << 0;
/// [`PlantDescriptor::flags`]: the plant runs in lockstep (it waits for every command, no
/// deadline, watchdogs off).
pub const DESCRIPTOR_FLAG_LOCKSTEP: u32 = 1 << 1;
/// Every flag bit [`PlantDescriptor::flags`] defines in this protocol version.
pub const DESCRIPTOR_FLAGS_KNOWN: u32 = DESCRIPTOR_FLAG_TELEMETRY | DESCRIPTOR_FLAG_LOCKSTEP;

impl PlantDescriptor {
    /// The announced safe command; `None` for an unknown rule or a ramp of 0 ticks (which
    /// [`check`](Self::check) rejects).
    pub fn safe_rule(&self) -> Option<SafeRule> {
        match (self.safe_rule, self.safe_ramp_ticks) {
            (SAFE_RULE_ZERO, 0) => Some(SafeRule::Zero),
            (SAFE_RULE_RAMP, r) if r >= 1 => Some(SafeRule::Ramp { ticks: r }),
            _ => None,
        }
    }

    /// Writes `rule` into `safe_rule` and `safe_ramp_ticks`.
    pub fn set_safe_rule(&mut self, rule: SafeRule) {
        (self.safe_rule, self.safe_ramp_ticks) = match rule {
            SafeRule::Zero => (SAFE_RULE_ZERO, 0),
            SafeRule::Ramp { ticks } => (SAFE_RULE_RAMP, ticks.max(1)),
        };
    }

    /// The plant's name (`None` when the field is not clean NUL-padded UTF-8).
    pub fn name(&self) -> Option<&str> {
        decode_name(&self.plant_name).ok()
    }

    /// The name of output y_i, i < n_outputs.
    pub fn output_name(&self, i: usize) -> Option<&str> {
        (i < self.n_outputs as usize && i < MAX_OUTPUTS)
            .then(|| decode_name(&self.signal_names[i]).ok())
            .flatten()
    }

    /// The name of input v_j, j < n_inputs.
    pub fn input_name(&self, j: usize) -> Option<&str> {
        (j < self.n_inputs as usize && j < MAX_INPUTS)
            .then(|| decode_name(&self.signal_names[MAX_OUTPUTS + j]).ok())
            .flatten()
    }

    /// Structural checks that do not depend on the receiver's config: counts in range, known
    /// flags, period > 0, command budget < period (unless lockstep), clean names, state orders
    /// that add up to `n_states`, a known safe rule, reserved fields zero. The version and the comparison with the
    /// controller's config are [`crate::handshake::check_descriptor`]'s job; call that first.
    pub fn check(&self) -> Result<(), SampleError> {
        check_flags("flags", self.flags, DESCRIPTOR_FLAGS_KNOWN)?;
        check_count("n_outputs", self.n_outputs, 1, MAX_OUTPUTS)?;
        check_count("n_inputs", self.n_inputs, 1, MAX_INPUTS)?;
        check_count("n_states", self.n_states, 0, MAX_STATES)?;
        if self.period_ns == 0 {
            return Err(SampleError::Invalid {
                field: "period_ns",
                reason: "must be > 0",
            });
        }
        if self.flags & DESCRIPTOR_FLAG_LOCKSTEP == 0
            && (self.command_budget_ns == 0 || self.command_budget_ns >= self.period_ns)
        {
            return Err(SampleError::Invalid {
                field: "command_budget_ns",
                reason: "must be in 1..period_ns outside lockstep",
            });
        }
        let n = self.n_outputs as usize;
        let sum: u64 = self.state_orders[..n].iter().map(|&m| u64::from(m)).sum();
        if sum != u64::from(self.n_states) || self.state_orders[n..].iter().any(|&m| m != 0) {
            return Err(SampleError::Invalid {
                field: "state_orders",
                reason: "state_orders[..n_outputs] must add up to n_states, the rest be 0",
            });
        }
        if self.flags & DESCRIPTOR_FLAG_TELEMETRY != 0 && self.n_states == 0 {
            return Err(SampleError::Invalid {
                field: "n_states",
                reason: "must be > 0 when the plant publishes telemetry",
            });
        }
        if decode_name(&self.plant_name).is_err() {
            return Err(SampleError::Invalid {
                field: "plant_name",
                reason: "not NUL-padded UTF-8",
            });
        }
        if self.signal_names.iter().any(|s| decode_name(s).is_err()) {
            return Err(SampleError::Invalid {
                field: "signal_names",
                reason: "not NUL-padded UTF-8",
            });
        }
        if self.safe_rule().is_none() {
            return Err(SampleError::Invalid {
                field: "safe_rule",
                reason: "must be 0 (zero, safe_ramp_ticks 0) or 1 (ramp, safe_ramp_ticks >= 1)",
            });
        }
        if self.reserved.iter().any(|&r| r != 0) {
            return Err(SampleError::Invalid {
                field: "reserved",
                reason: "must be zero",
            });
        }
        Ok(())
    }
}

// Compile-time layout: these are the numbers in PROTOCOL.md (the doc_sync test checks the
// document against the same offsets).
const _: () = assert!(size_of::<PlantOutput>() == 200);
const _: () = assert!(align_of::<PlantOutput>() == 8);
const _: () = assert!(core::mem::offset_of!(PlantOutput, run_id) == 0);
const _: () = assert!(core::mem::offset_of!(PlantOutput, seq) == 8);
const _: () = assert!(core::mem::offset_of!(PlantOutput, t_plant_s) == 16);
const _: () = assert!(core::mem::offset_of!(PlantOutput, t_pub_ns) == 24);
const _: () = assert!(core::mem::offset_of!(PlantOutput, deadline_ns) == 32);
const _: () = assert!(core::mem::offset_of!(PlantOutput, n_outputs) == 40);
const _: () = assert!(core::mem::offset_of!(PlantOutput, flags) == 44);
const _: () = assert!(core::mem::offset_of!(PlantOutput, y) == 48);
const _: () = assert!(core::mem::offset_of!(PlantOutput, applied_seq) == 112);
const _: () = assert!(core::mem::offset_of!(PlantOutput, episode_start) == 120);
const _: () = assert!(core::mem::offset_of!(PlantOutput, n_inputs) == 128);
const _: () = assert!(core::mem::offset_of!(PlantOutput, applied_kind) == 132);
const _: () = assert!(core::mem::offset_of!(PlantOutput, applied_v) == 136);

const _: () = assert!(size_of::<PlantDescriptor>() == 400);
const _: () = assert!(align_of::<PlantDescriptor>() == 8);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, protocol_version) == 0);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, flags) == 4);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, run_id) == 8);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, period_ns) == 16);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, command_budget_ns) == 24);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, n_outputs) == 32);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, n_inputs) == 36);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, n_states) == 40);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, watchdog_ticks) == 44);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, state_orders) == 48);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, plant_name) == 80);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, signal_names) == 112);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, safe_rule) == 368);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, safe_ramp_ticks) == 372);
const _: () = assert!(core::mem::offset_of!(PlantDescriptor, reserved) == 376);

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::encode_name;

    fn output() -> PlantOutput {
        PlantOutput {
            run_id: 7,
            seq: 3,
            t_plant_s: 0.003,
            n_outputs: 2,
            y: [1.0, -2.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            n_inputs: 2,
            applied_kind: APPLIED_HELD,
            applied_seq: 1,
            episode_start: 2,
            applied_v: [0.5, -0.5, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn applied_fields_decode_and_round_trip() {
        let a = output().applied().unwrap();
        assert_eq!(a.kind, AppliedKind::Held);
        assert_eq!(a.seq, Some(1));
        assert_eq!(a.episode_start, Some(2));
        assert_eq!(&a.v[..3], &[0.5, -0.5, 0.0]);
        let mut s = PlantOutput {
            n_inputs: 2,
            ..Default::default()
        };
        s.set_applied(&a);
        assert_eq!(s.applied(), Some(a));
        // The sentinels: a new command has no episode, a safe one no seq.
        let new = AppliedCommand {
            kind: AppliedKind::New,
            seq: Some(4),
            ..Default::default()
        };
        s.set_applied(&new);
        assert_eq!((s.applied_seq, s.episode_start), (4, NO_TICK));
        s.set_applied(&AppliedCommand::default());
        assert_eq!((s.applied_kind, s.applied_seq), (APPLIED_NONE, NO_SEQ));
        let mut safe = output();
        safe.applied_kind = APPLIED_SAFE;
        assert_eq!(safe.applied().unwrap().seq, None);
        for k in [
            AppliedKind::None,
            AppliedKind::New,
            AppliedKind::Held,
            AppliedKind::Safe,
        ] {
            assert_eq!(AppliedKind::from_code(k.code()), Some(k));
        }
        assert_eq!(AppliedKind::from_code(4), None);
    }

    #[test]
    fn output_check_rejects_bad_applied_fields() {
        let mut s = output();
        s.applied_v[1] = f64::NAN;
        assert_eq!(
            s.check(),
            Err(SampleError::NonFinite {
                field: "applied_v",
                index: 1
            })
        );
        let mut s = output();
        s.applied_kind = 4;
        assert!(matches!(
            s.check(),
            Err(SampleError::Invalid {
                field: "applied_kind",
                ..
            })
        ));
        assert_eq!(s.applied(), None);
        let mut s = output();
        s.applied_seq = NO_SEQ;
        assert!(matches!(
            s.check(),
            Err(SampleError::Invalid {
                field: "applied_seq",
                ..
            })
        ));
        for n in [0, MAX_INPUTS as u32 + 1] {
            let mut s = output();
            s.n_inputs = n;
            assert!(matches!(
                s.check(),
                Err(SampleError::CountOutOfRange {
                    field: "n_inputs",
                    ..
                })
            ));
            assert!(s.applied_inputs().is_empty());
        }
    }

    #[test]
    fn output_check_ignores_entries_past_the_count() {
        assert_eq!(output().check(), Ok(()));
        assert_eq!(output().outputs(), &[1.0, -2.0]);
    }

    #[test]
    fn output_check_rejects_bad_samples() {
        let mut s = output();
        s.y[1] = f64::INFINITY;
        assert_eq!(
            s.check(),
            Err(SampleError::NonFinite {
                field: "y",
                index: 1
            })
        );
        let mut s = output();
        s.t_plant_s = f64::NAN;
        assert!(matches!(
            s.check(),
            Err(SampleError::NonFinite {
                field: "t_plant_s",
                ..
            })
        ));
        for n in [0, MAX_OUTPUTS as u32 + 1, u32::MAX] {
            let mut s = output();
            s.n_outputs = n;
            assert!(matches!(
                s.check(),
                Err(SampleError::CountOutOfRange {
                    field: "n_outputs",
                    ..
                })
            ));
            assert!(s.outputs().is_empty());
        }
        let mut s = output();
        s.flags = 1 << 31;
        assert_eq!(
            s.check(),
            Err(SampleError::UnknownFlags {
                field: "flags",
                bits: 1 << 31
            })
        );
    }

    pub(crate) fn descriptor() -> PlantDescriptor {
        let mut d = PlantDescriptor {
            protocol_version: crate::PROTOCOL_VERSION,
            flags: DESCRIPTOR_FLAG_TELEMETRY,
            run_id: 42,
            period_ns: 1_000_000,
            command_budget_ns: 500_000,
            n_outputs: 2,
            n_inputs: 2,
            n_states: 4,
            watchdog_ticks: 10,
            state_orders: [2, 2, 0, 0, 0, 0, 0, 0],
            plant_name: encode_name("example1").unwrap(),
            ..Default::default()
        };
        d.signal_names[0] = encode_name("y1").unwrap();
        d.signal_names[1] = encode_name("y2").unwrap();
        d.signal_names[MAX_OUTPUTS] = encode_name("v1").unwrap();
        d.signal_names[MAX_OUTPUTS + 1] = encode_name("v2").unwrap();
        d
    }

    #[test]
    fn descriptor_accessors_and_check() {
        let d = descriptor();
        assert_eq!(d.check(), Ok(()));
        assert_eq!(d.name(), Some("example1"));
        assert_eq!(d.output_name(1), Some("y2"));
        assert_eq!(d.output_name(2), None);
        assert_eq!(d.input_name(0), Some("v1"));
        assert_eq!(d.input_name(2), None);
    }

    #[test]
    fn descriptor_check_rejects_inconsistent_fields() {
        type Case = (&'static str, fn(&mut PlantDescriptor));
        let cases: [Case; 10] = [
            ("n_outputs", |d| d.n_outputs = 9),
            ("n_inputs", |d| d.n_inputs = 0),
            ("period_ns", |d| d.period_ns = 0),
            ("command_budget_ns", |d| d.command_budget_ns = 1_000_000),
            ("state_orders", |d| d.state_orders[1] = 3),
            ("state_orders", |d| d.state_orders[5] = 1),
            ("plant_name", |d| d.plant_name[31] = b'x'),
            ("reserved", |d| d.reserved[0] = 1),
            ("safe_rule", |d| d.safe_rule = 2),
            ("safe_rule", |d| d.safe_rule = SAFE_RULE_RAMP),
        ];
        for (field, break_it) in cases {
            let mut d = descriptor();
            break_it(&mut d);
            let err = d.check().expect_err(field);
            let got = match err {
                SampleError::CountOutOfRange { field, .. } | SampleError::Invalid { field, .. } => {
                    field
                }
                other => panic!("{field}: unexpected {other:?}"),
            };
            assert_eq!(got, field);
        }
    }

    #[test]
    fn the_safe_rule_is_announced_and_read_back() {
        let mut d = descriptor();
        assert_eq!(d.safe_rule(), Some(SafeRule::Zero));
        d.set_safe_rule(SafeRule::Ramp { ticks: 50 });
        assert_eq!((d.safe_rule, d.safe_ramp_ticks), (SAFE_RULE_RAMP, 50));
        assert_eq!(d.safe_rule(), Some(SafeRule::Ramp { ticks: 50 }));
        assert_eq!(d.check(), Ok(()));
        let mut v = [0.0; 2];
        SafeRule::Ramp { ticks: 4 }.command(1, &[2.0, -4.0], &mut v);
        assert_eq!(v, [1.5, -3.0]);
        SafeRule::Ramp { ticks: 4 }.command(9, &[2.0, -4.0], &mut v);
        assert_eq!(v, [0.0, -0.0]);
        SafeRule::Zero.command(1, &[2.0, -4.0], &mut v);
        assert_eq!(v, [0.0, -0.0]);
        d.safe_ramp_ticks = 3;
        d.safe_rule = SAFE_RULE_ZERO;
        assert_eq!(d.safe_rule(), None);
    }

    #[test]
    fn lockstep_descriptor_needs_no_command_budget() {
        let mut d = descriptor();
        d.flags |= DESCRIPTOR_FLAG_LOCKSTEP;
        d.command_budget_ns = 0;
        d.watchdog_ticks = 0;
        assert_eq!(d.check(), Ok(()));
    }
}
