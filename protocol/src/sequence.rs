//! The sequence-number and echo rules of `PROTOCOL.md`, as pure functions: given a received
//! sample and what the receiver knows, say what the sample is. The daemons act on the answer
//! (apply, count as late, reject and count as a bad sample); no IPC happens here.

use crate::plant_to_controller::OUTPUT_FLAG_LOCKSTEP;
use crate::{Command, PlantOutput};

/// What a received [`Command`] is, for the plant at its current tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandMatch {
    /// It answers the current tick, and is the first to do so: apply it.
    Current,
    /// It answers an earlier tick: count it in `late_commands` and discard it. Not a fault.
    Late {
        /// How many ticks behind the current one it is (≥ 1).
        behind: u64,
    },
    /// A second command for a tick that already has one: reject (bad sample).
    Duplicate,
    /// Its run id is not this plant's: reject (bad sample).
    ForeignRun,
    /// It answers a tick that was never published: reject (bad sample).
    Future,
}

/// Classifies `cmd` for a plant of run `run_id` whose latest published sample has sequence
/// number `published` (`None` before the first one), and which has or has not `answered` that
/// tick already. Call [`Command::check`] first: a command that fails it is a bad sample whatever
/// its sequence number.
pub fn classify_command(
    cmd: &Command,
    run_id: u64,
    published: Option<u64>,
    answered: bool,
) -> CommandMatch {
    if cmd.run_id != run_id {
        return CommandMatch::ForeignRun;
    }
    let Some(k) = published else {
        return CommandMatch::Future;
    };
    match cmd.seq.cmp(&k) {
        core::cmp::Ordering::Greater => CommandMatch::Future,
        core::cmp::Ordering::Less => CommandMatch::Late {
            behind: k - cmd.seq,
        },
        core::cmp::Ordering::Equal if answered => CommandMatch::Duplicate,
        core::cmp::Ordering::Equal => CommandMatch::Current,
    }
}

/// What a received [`PlantOutput`] is, for the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputMatch {
    /// A new sample: answer it. `skipped` samples between the last one and this one were never
    /// received (0 normally).
    Next {
        /// How many sequence numbers were skipped.
        skipped: u64,
    },
    /// The same sequence number as the last one: reject (bad sample).
    Duplicate,
    /// An older sequence number than the last one: reject (bad sample).
    Old,
    /// Its run id is not the one of the accepted descriptor: reject (bad sample). A restarted
    /// plant announces its new run id with a new descriptor first.
    ForeignRun,
    /// Its timestamps cannot be real: published after `now`, published before its own deadline,
    /// or a deadline that does not advance by exactly `period_ns` per sequence number. Reject
    /// (bad sample). The timestamps are not checked in lockstep.
    Future,
}

/// The last sample the controller accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LastOutput {
    /// Its sequence number.
    pub seq: u64,
    /// Its `deadline_ns`.
    pub deadline_ns: u64,
}

/// Classifies `y` for a controller that accepted the descriptor of run `run_id` (period
/// `period_ns`), last accepted `last` (`None` before the first sample) and reads
/// CLOCK_MONOTONIC `now_ns` after receiving `y`. Call [`PlantOutput::check`] first.
pub fn classify_output(
    y: &PlantOutput,
    run_id: u64,
    period_ns: u64,
    last: Option<LastOutput>,
    now_ns: u64,
) -> OutputMatch {
    if y.run_id != run_id {
        return OutputMatch::ForeignRun;
    }
    let lockstep = y.flags & OUTPUT_FLAG_LOCKSTEP != 0;
    if !lockstep && (y.t_pub_ns > now_ns || y.deadline_ns > y.t_pub_ns) {
        return OutputMatch::Future;
    }
    let Some(last) = last else {
        return OutputMatch::Next { skipped: 0 };
    };
    if y.seq == last.seq {
        return OutputMatch::Duplicate;
    }
    if y.seq < last.seq {
        return OutputMatch::Old;
    }
    let steps = y.seq - last.seq;
    // deadline_ns = start_ns + seq·period_ns exactly (integer ns), so it advances by period_ns
    // per sequence number; a sample that breaks this claims a tick that has not happened.
    let advance = steps
        .checked_mul(period_ns)
        .and_then(|d| last.deadline_ns.checked_add(d));
    if advance != Some(y.deadline_ns) {
        return OutputMatch::Future;
    }
    OutputMatch::Next { skipped: steps - 1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(run_id: u64, seq: u64) -> Command {
        Command {
            run_id,
            seq,
            n_inputs: 1,
            ..Default::default()
        }
    }

    #[test]
    fn command_rules() {
        assert_eq!(
            classify_command(&cmd(1, 5), 1, Some(5), false),
            CommandMatch::Current
        );
        assert_eq!(
            classify_command(&cmd(1, 5), 1, Some(5), true),
            CommandMatch::Duplicate
        );
        assert_eq!(
            classify_command(&cmd(1, 3), 1, Some(5), false),
            CommandMatch::Late { behind: 2 }
        );
        assert_eq!(
            classify_command(&cmd(1, 6), 1, Some(5), false),
            CommandMatch::Future
        );
        assert_eq!(
            classify_command(&cmd(1, 0), 1, None, false),
            CommandMatch::Future
        );
        assert_eq!(
            classify_command(&cmd(2, 5), 1, Some(5), false),
            CommandMatch::ForeignRun
        );
    }

    const T: u64 = 1_000_000;
    const START: u64 = 10_000_000;

    fn y(seq: u64, pub_delay: u64) -> PlantOutput {
        let deadline_ns = START + seq * T;
        PlantOutput {
            run_id: 9,
            seq,
            deadline_ns,
            t_pub_ns: deadline_ns + pub_delay,
            n_outputs: 1,
            ..Default::default()
        }
    }

    fn last(seq: u64) -> Option<LastOutput> {
        Some(LastOutput {
            seq,
            deadline_ns: START + seq * T,
        })
    }

    #[test]
    fn output_rules() {
        let now = START + 100 * T;
        assert_eq!(
            classify_output(&y(3, 10), 9, T, None, now),
            OutputMatch::Next { skipped: 0 }
        );
        assert_eq!(
            classify_output(&y(4, 10), 9, T, last(3), now),
            OutputMatch::Next { skipped: 0 }
        );
        assert_eq!(
            classify_output(&y(7, 10), 9, T, last(3), now),
            OutputMatch::Next { skipped: 3 }
        );
        assert_eq!(
            classify_output(&y(3, 10), 9, T, last(3), now),
            OutputMatch::Duplicate
        );
        assert_eq!(
            classify_output(&y(2, 10), 9, T, last(3), now),
            OutputMatch::Old
        );
        assert_eq!(
            classify_output(&y(4, 10), 8, T, last(3), now),
            OutputMatch::ForeignRun
        );
    }

    #[test]
    fn outputs_from_the_future_are_rejected() {
        let now = START + 100 * T;
        // published after now
        assert_eq!(
            classify_output(&y(101, 0), 9, T, last(99), now),
            OutputMatch::Future
        );
        // published before its own deadline
        let mut s = y(50, 0);
        s.t_pub_ns = s.deadline_ns - 1;
        assert_eq!(
            classify_output(&s, 9, T, last(49), now),
            OutputMatch::Future
        );
        // a sequence number that jumps ahead of the clock
        let mut s = y(50, 0);
        s.seq = 1_000_000;
        assert_eq!(
            classify_output(&s, 9, T, last(49), now),
            OutputMatch::Future
        );
        // lockstep: the plant may run ahead of real time, timestamps are not checked
        let mut s = y(1_000, 0);
        s.flags = OUTPUT_FLAG_LOCKSTEP;
        s.t_pub_ns = 0;
        assert_eq!(
            classify_output(&s, 9, T, last(999), now),
            OutputMatch::Next { skipped: 0 }
        );
    }
}
