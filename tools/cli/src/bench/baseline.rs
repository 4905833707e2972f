//! (c) The timer baseline, cyclictest-style: a bare timer loop on the plant's core, no IPC.
//!
//! The peer process (`fuzzloop-bench-peer --role timer`) pins itself to the plant's core, takes
//! the same RT settings as the loop (and, as the daemons do, a timer slack of 1 ns), and runs the
//! plant's [`Ticker`] (drift-free grid, `Skip` policy, the plant's late tolerance) in four modes,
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

use fuzzloop_rt::clock::{Clock, MonotonicClock, duration_ns};
use fuzzloop_rt::latency::LatencySet;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};

use super::hist::{self, Hist};
use super::peer::{PeerSummary, TIMER_PHASES, set_up, write_results};
use super::{BenchPeerArgs, BenchPlan, Binaries, PeerRole, TimerBaseline};
use crate::error::ToolError;

/// The plant's late tolerance (a deadline passed by at most this much is fired late, not
/// skipped), as in `plant-daemon`.
const LATE_TOLERANCE_NS: u64 = 5_000;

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

/// The peer: both timer modes, then the log.
pub fn timer_peer(args: &BenchPeerArgs) -> Result<(), ToolError> {
    let path = args
        .out
        .clone()
        .ok_or_else(|| ToolError::Usage("bench-peer --role timer: --out is required".into()))?;
    let rt = set_up(args.core, args.rt)?;
    let stop = Shutdown::install().map_err(|e| ToolError::Daemon(e.to_string()))?;
    let clock = MonotonicClock;
    let period_ns = duration_ns(args.interval).max(1);
    let ticks = (duration_ns(args.duration) / period_ns).max(1);
    let mut set = LatencySet::new(&TIMER_PHASES, 1_000_000_000, ticks as usize)
        .map_err(|e| ToolError::Daemon(e.to_string()))?;
    let cpu0 = fuzzloop_rt::process::cpu_times();
    let t_start = clock.now_ns();
    let start_ns = t_start + 10 * period_ns.max(1_000_000);
    let mut overruns = 0;
    let mut next_start = start_ns;
    let window = duration_ns(args.spin_window);
    // (phase, spin window, timer slack in ns: 0 = the thread's default, 50 µs).
    let modes = [
        (TIMER_PHASES[0], window, 1),
        (TIMER_PHASES[1], 0, 1),
        (TIMER_PHASES[2], window, 0),
        (TIMER_PHASES[3], 0, 0),
    ];
    for (phase, window_ns, slack) in modes {
        // SAFETY: PR_SET_TIMERSLACK takes a plain integer (0 restores the default).
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack as libc::c_ulong, 0, 0, 0) };
        let id = set.id(phase).expect("named above");
        let mut ticker = Ticker::new(next_start, period_ns, OverrunPolicy::Skip)
            .map_err(|e| ToolError::Daemon(e.to_string()))?
            .with_late_tolerance(LATE_TOLERANCE_NS);
        while ticker.next_index() < ticks && !stop.requested() {
            let tick = ticker.wait(&clock, window_ns);
            set.record(id, tick.deadline_ns, tick.lateness_ns());
        }
        overruns += ticker.overruns();
        next_start = ticker.deadline_ns(ticks) + period_ns;
    }
    let wall_s = (clock.now_ns() - t_start) as f64 * 1e-9;
    let summary = PeerSummary {
        schema_version: super::peer::SCHEMA_VERSION,
        role: "timer".into(),
        recorded: set.get("wake").map(|p| p.histogram().count()).unwrap_or(0),
        lost: overruns,
        rt,
        cpu_pct: fuzzloop_rt::process::cpu_times().percent_since(&cpu0, wall_s),
    };
    write_results(&path, &set, start_ns, &summary)
}
