//! (c) The timer baseline, cyclictest-style: a bare timer loop on the plant's core, no IPC.
//!
//! The peer process (`fuzzloop-bench-peer --role timer`) pins itself to the plant's core, takes
//! the same RT settings as the loop (and, as the daemons do, a timer slack of 1 ns), and runs the
//! plant's [`Ticker`](fuzzloop_rt::ticker::Ticker) (drift-free grid, `Skip` policy, the plant's late tolerance) in four modes,
//! `--baseline-duration` each, recording every tick's wake-up lateness (woke − deadline):
//!
//! - `wake`: with the loop's hybrid wait (sleep until deadline − spin window, then spin): what
//!   the plant's `wake` phase would be with nothing else to do;
//! - `wake_sleep_only`: sleeping to the deadline, no spin (what cyclictest measures): the VM's
//!   own wake-up cost, which every `blocking` wait pays on every sample;
//! - `wake_default_slack`, `wake_sleep_only_default_slack`: the same two with the thread's
//!   default timer slack (50 µs). A SCHED_OTHER thread's sleeps (`clock_nanosleep`, `ppoll`) may
//!   end up to its timer slack after the asked-for instant, and on an idle core they do; this is
//!   what a loop pays that does not set its slack (the daemons set 1 ns; a SCHED_FIFO thread has
//!   none).
//!
//! The loop's `wake` against the first shows what the loop adds; the second against the first
//! shows what the spin window hides.

use std::collections::BTreeMap;
use std::path::Path;

use super::hist::{self, Hist};
use super::{BenchPlan, Binaries, PeerRole, TimerBaseline};
use crate::error::ToolError;

/// The baseline's result: bench.json's part and the histograms by phase.
#[derive(Debug, Clone)]
pub struct Baseline {
    /// `timer_baseline`.
    pub result: TimerBaseline,
    /// `wake`, `wake_sleep_only`.
    pub hists: BTreeMap<String, Hist>,
}

/// Runs the timer peer on the plant's core and reads its log.
pub fn run(plan: &BenchPlan, bins: &Binaries, dir: &Path) -> Result<Baseline, ToolError> {
    let log = dir.join("hlog").join("timer-baseline.hlog");
    let mut args = vec![
        "--core".to_string(),
        plan.cores[0].to_string(),
        "--interval".into(),
        fuzzloop_rt::duration::format_duration(plan.period),
        "--spin-window".into(),
        fuzzloop_rt::duration::format_duration(plan.spin_window),
        "--duration".into(),
        fuzzloop_rt::duration::format_duration(plan.baseline),
        "--out".into(),
        log.display().to_string(),
    ];
    if plan.rt {
        args.push("--rt".into());
    }
    let limit = 4.0 * plan.baseline.as_secs_f64() + 20.0;
    let mut child = super::pingpong::spawn_peer(bins, PeerRole::Timer, &args, dir, "timer")?;
    super::pingpong::wait_peer(&mut child, "timer", limit)?;
    let hists = hist::read_log(&log)?;
    let p = |k: &str| hists.get(k).map(hist::percentiles).unwrap_or_default();
    Ok(Baseline {
        result: TimerBaseline {
            wake: p("wake"),
            wake_sleep_only: p("wake_sleep_only"),
            wake_default_slack: p("wake_default_slack"),
            wake_sleep_only_default_slack: p("wake_sleep_only_default_slack"),
        },
        hists,
    })
}
