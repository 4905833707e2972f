//! Why a run stopped early: the typed `aborted` of plant.json, controller.json and report.json.
//!
//! contract.md writes a reason as one string. The ones a peer, the protocol or the supervisor
//! (`fuzzloop run`) causes start with their kind and a colon (`plant_gone: the plant's output
//! publisher left ...`); a state that left `run.bound` or a failed step is the message alone. [`AbortReason`] is that string parsed: it
//! serialises to exactly the contract's text and reads it back, so the daemons, `merge` and the
//! tests all match on a variant instead of a prefix.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `"aborted": {"reason": .., "t_s": ..}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aborted {
    /// What happened.
    pub reason: AbortReason,
    /// Plant time at which it happened (of the last sample seen; 0 before the first).
    pub t_s: f64,
}

impl Aborted {
    /// An abort at plant time `t_s`.
    pub fn new(reason: AbortReason, t_s: f64) -> Self {
        Aborted { reason, t_s }
    }
}

/// Why a run stopped early. The detail is the text after the kind.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AbortReason {
    /// `protocol_mismatch: ...`: the handshake refused the peer; the loop did not start.
    ProtocolMismatch(String),
    /// `plant_timeout: ...`: no plant announced itself in time.
    PlantTimeout(String),
    /// `controller_timeout: ...`: no controller answered the plant's descriptor in time
    /// (`plant-daemon --controller-timeout`).
    ControllerTimeout(String),
    /// `plant_gone: ...`: the plant left, or stayed silent for `--plant-timeout`.
    PlantGone(String),
    /// `controller_gone: ...`: the controller left (lockstep), or died.
    ControllerGone(String),
    /// `daemon_died: ...`: a daemon died without its files (the supervisor or `merge` saw it).
    DaemonDied(String),
    /// `interrupted: ...`: `fuzzloop run` got SIGINT/SIGTERM and stopped the daemons (the
    /// supervisor's reason, in report.json only).
    Interrupted(String),
    /// `timed_out: ...`: a daemon still running at the planned end plus grace, stopped by the
    /// supervisor (report.json only).
    TimedOut(String),
    /// A state or a command not finite, or beyond `run.bound`; a failed controller step. The
    /// message alone (`plant state x11 is not finite (NaN)`).
    Unbounded(String),
}

impl AbortReason {
    /// The kinds written as `kind: detail`, in the order they are tried when reading.
    pub const PREFIXED: [&'static str; 8] = [
        "protocol_mismatch",
        "plant_timeout",
        "controller_timeout",
        "plant_gone",
        "controller_gone",
        "daemon_died",
        "interrupted",
        "timed_out",
    ];

    /// The kind (`plant_gone`), or `unbounded` for a message without one.
    pub fn kind(&self) -> &'static str {
        match self {
            AbortReason::ProtocolMismatch(_) => "protocol_mismatch",
            AbortReason::PlantTimeout(_) => "plant_timeout",
            AbortReason::ControllerTimeout(_) => "controller_timeout",
            AbortReason::PlantGone(_) => "plant_gone",
            AbortReason::ControllerGone(_) => "controller_gone",
            AbortReason::DaemonDied(_) => "daemon_died",
            AbortReason::Interrupted(_) => "interrupted",
            AbortReason::TimedOut(_) => "timed_out",
            AbortReason::Unbounded(_) => "unbounded",
        }
    }

    /// The text after the kind (all of it for [`AbortReason::Unbounded`]).
    pub fn detail(&self) -> &str {
        match self {
            AbortReason::ProtocolMismatch(d)
            | AbortReason::PlantTimeout(d)
            | AbortReason::ControllerTimeout(d)
            | AbortReason::PlantGone(d)
            | AbortReason::ControllerGone(d)
            | AbortReason::DaemonDied(d)
            | AbortReason::Interrupted(d)
            | AbortReason::TimedOut(d)
            | AbortReason::Unbounded(d) => d,
        }
    }

    /// Whether a peer, the protocol or the supervisor stopped it (the loop could not go on),
    /// rather than the loop's own state.
    pub fn is_peer(&self) -> bool {
        !matches!(self, AbortReason::Unbounded(_))
    }

    /// Parses contract.md's text.
    pub fn parse(text: &str) -> Self {
        for kind in Self::PREFIXED {
            if let Some(rest) = text.strip_prefix(kind).and_then(|r| r.strip_prefix(':')) {
                let d = rest.trim_start().to_string();
                return match kind {
                    "protocol_mismatch" => AbortReason::ProtocolMismatch(d),
                    "plant_timeout" => AbortReason::PlantTimeout(d),
                    "controller_timeout" => AbortReason::ControllerTimeout(d),
                    "plant_gone" => AbortReason::PlantGone(d),
                    "controller_gone" => AbortReason::ControllerGone(d),
                    "daemon_died" => AbortReason::DaemonDied(d),
                    "interrupted" => AbortReason::Interrupted(d),
                    _ => AbortReason::TimedOut(d),
                };
            }
        }
        AbortReason::Unbounded(text.to_string())
    }
}

impl std::fmt::Display for AbortReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AbortReason::Unbounded(d) => f.write_str(d),
            other => write!(f, "{}: {}", other.kind(), other.detail()),
        }
    }
}

impl Serialize for AbortReason {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for AbortReason {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(AbortReason::parse(&String::deserialize(d)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_read_back_what_they_write() {
        for text in [
            "protocol_mismatch: period 1ms != 2ms",
            "plant_timeout: no plant announced itself",
            "controller_timeout: no controller answered within 30s",
            "plant_gone: no sample for 30.0 s (--plant-timeout)",
            "controller_gone: the controller left the loop",
            "daemon_died: plant-daemon was killed by SIGKILL",
            "interrupted: fuzzloop run got SIGINT and stopped both daemons",
            "timed_out: plant-daemon still running at the planned end plus grace",
            "plant state x11 is not finite (NaN)",
            "controller step failed: singular",
        ] {
            let r = AbortReason::parse(text);
            assert_eq!(r.to_string(), text);
            let json = serde_json::to_string(&Aborted::new(r.clone(), 1.5)).unwrap();
            let back: Aborted = serde_json::from_str(&json).unwrap();
            assert_eq!(back.reason, r);
        }
        assert_eq!(
            AbortReason::parse("plant_gone: x"),
            AbortReason::PlantGone("x".into())
        );
        assert!(!AbortReason::parse("plant state x = 1e7 is outside").is_peer());
        assert_eq!(AbortReason::parse("plant_goner").kind(), "unbounded");
        assert!(AbortReason::parse("interrupted: SIGINT").is_peer());
        assert_eq!(AbortReason::parse("timed_out: x").kind(), "timed_out");
    }
}
