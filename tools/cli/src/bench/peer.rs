//! `fuzzloop-bench-peer` (a binary of its own, beside `fuzzloop`): the processes of the
//! ping-pong floor and of the timer baseline, run by `bench` as children of its own (never by
//! hand).
//!
//! **ping** (the plant's side of the transport, on the plant's core): publishes a
//! [`PlantOutput`] at every grid point `start + k·interval` (the plant's ticker and hybrid wait),
//! then waits for the echo with the pair's wait strategy, as the plant waits for its command
//! (`spin` and `predict` spin at once: the echo is due within microseconds; `blocking` blocks in
//! the transport). It records per round trip:
//!
//! - `rtt`: its publish stamp → the echo's receipt;
//! - `one_way`: rtt / 2;
//! - `y_oneway`: its publish stamp → the pong's receive stamp (both on `CLOCK_MONOTONIC`);
//! - `v_oneway`: the pong's publish stamp → its receipt.
//!
//! Paced at the loop's period, the ping pays what the plant pays: it publishes right after a
//! sleep, with cold caches. Paced faster than the spin window (the bench's "hot" floor, 20 µs),
//! it never sleeps: the transport's own cost with hot caches on both sides.
//!
//! **pong** (the controller's side, on the controller's core): waits for each sample with the
//! pair's strategy exactly as the controller does (`predict`: sleep until the next grid point
//! minus the spin window, then spin) and answers at once with a [`Command`] that echoes `seq`
//! and carries its two stamps.
//!
//! The two meet with a minimal handshake over the same transport (descriptor, hello; the
//! protocol's checks are not needed here), and the ping's last sample has `OUTPUT_FLAG_LAST`.
//!
//! With `--clocks-differ` (`bench --across-netns`: the ping in a time namespace of its own) the
//! ping records `rtt` and `one_way` only, and the pong maps the ping's grid onto its own clock
//! by the least receipt-minus-publish it has seen.
//!
//! **timer**: the baseline ([`super::baseline`]).
//!
//! Nothing in the measured loops allocates: the histograms and raw buffers are sized before.

use std::path::Path;
use std::time::Duration;

use fuzzloop_protocol::controller_to_plant::HELLO_ACCEPTED;
use fuzzloop_protocol::plant_to_controller::OUTPUT_FLAG_LAST;
use fuzzloop_protocol::{Command, ControllerHello, PROTOCOL_VERSION, PlantDescriptor, PlantOutput};
use fuzzloop_rt::affinity::{RtReport, apply_rt, pin_to_core};
use fuzzloop_rt::clock::{Clock, MonotonicClock, duration_ns};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::latency::{IntervalLogOptions, LatencySet};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};
use fuzzloop_rt::wait::sleep_then_spin_until;
use fuzzloop_transport::select::{open_controller, open_plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport, TransportError, WaitPlan};
use serde::{Deserialize, Serialize};

use super::{BenchPeerArgs, PeerRole, RT_PRIORITY};
use crate::error::ToolError;

/// How long ping and pong wait for each other before giving up.
const MEET_TIMEOUT_NS: u64 = 15_000_000_000;
/// The ping-pong's phases, in the log's tag order.
pub const PINGPONG_PHASES: [&str; 4] = ["rtt", "one_way", "y_oneway", "v_oneway"];
/// The baseline's phases (see [`super::baseline`]).
pub const TIMER_PHASES: [&str; 4] = [
    "wake",
    "wake_sleep_only",
    "wake_default_slack",
    "wake_sleep_only_default_slack",
];

/// The `schema_version` of a peer's `<log>.json` (contract.md, "JSON files").
pub const SCHEMA_VERSION: u32 = 1;

/// What a peer writes beside its log (`<log>.json`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct PeerSummary {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `ping` or `timer`.
    pub role: String,
    /// Round trips (or ticks) recorded.
    pub recorded: u64,
    /// Round trips without an echo in time (ping); overruns (timer).
    pub lost: u64,
    /// What the kernel granted.
    pub rt: RtReport,
    /// CPU time of this process over its wall time, %.
    pub cpu_pct: f64,
}

impl PeerSummary {
    /// Reads the summary a peer wrote at `path`, checking its schema version.
    pub fn read(path: &Path) -> Result<Self, ToolError> {
        let text = std::fs::read_to_string(path).map_err(|e| ToolError::io(path, e))?;
        let bad = |why: String| ToolError::Daemon(format!("{}: {why}", path.display()));
        let s: PeerSummary = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if s.schema_version != SCHEMA_VERSION {
            return Err(bad(format!(
                "schema_version {}, this build reads {SCHEMA_VERSION}",
                s.schema_version
            )));
        }
        Ok(s)
    }
}

fn transport_err(e: TransportError) -> ToolError {
    ToolError::Daemon(format!("bench-peer: {e}"))
}

/// Pins to `core`, asks for the RT settings and sets the timer slack to 1 ns, as the daemons
/// do; refusals are reported, not fatal.
pub fn set_up(core: usize, rt: bool) -> Result<RtReport, ToolError> {
    pin_to_core(core).map_err(|e| ToolError::Usage(format!("--core {core}: {e}")))?;
    let granted = if rt {
        apply_rt(Some(RT_PRIORITY), true)
    } else {
        apply_rt(None, false)
    };
    let mut report = RtReport::new(vec![core], &granted);
    if let Err(e) = fuzzloop_rt::process::set_timer_slack_ns(1) {
        report.refused.push(e);
    }
    for r in &report.refused {
        eprintln!("bench-peer: {r}");
    }
    Ok(report)
}

/// Runs the peer `args.role`.
pub fn run(args: &BenchPeerArgs) -> Result<(), ToolError> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match args.role {
        PeerRole::Ping => ping(args),
        PeerRole::Pong => pong(args),
        PeerRole::Timer => timer_peer(args),
    }
}

fn out_path(args: &BenchPeerArgs) -> Result<&Path, ToolError> {
    args.out
        .as_deref()
        .ok_or_else(|| ToolError::Usage("bench-peer: --out is required for this role".into()))
}

/// Writes `set` as an interval log at `path` and the summary at `path.json`.
pub fn write_results(
    path: &Path,
    set: &LatencySet,
    start_ns: u64,
    summary: &PeerSummary,
) -> Result<(), ToolError> {
    let mut opts = IntervalLogOptions::new(start_ns);
    opts.comments
        .push(format!("fuzzloop-bench-peer --role {}", summary.role));
    set.write_interval_log_file(path, &opts)
        .map_err(|e| ToolError::Daemon(format!("{}: {e}", path.display())))?;
    let json_path = path.with_extension("json");
    let json =
        serde_json::to_string_pretty(summary).map_err(|e| ToolError::Daemon(e.to_string()))?;
    std::fs::write(&json_path, json).map_err(|e| ToolError::io(&json_path, e))
}

fn ping(args: &BenchPeerArgs) -> Result<(), ToolError> {
    let path = out_path(args)?.to_path_buf();
    let rt = set_up(args.core, args.rt)?;
    let wait = WaitStrategy::from(args.wait);
    let blocking = wait == WaitStrategy::Blocking;
    let mut t = open_plant(args.transport, &args.loop_name, blocking).map_err(transport_err)?;
    // This peer's own handshake is loose (any hello of its run): hold every port from the start.
    t.open_data().map_err(transport_err)?;
    let stop = Shutdown::install().map_err(|e| ToolError::Daemon(e.to_string()))?;
    let clock = MonotonicClock;
    let interval_ns = duration_ns(args.interval).max(1);
    let spin_ns = duration_ns(args.spin_window);
    let warmup = (args.n / 10).clamp(10, 200);
    let total = warmup + args.n;
    let mut set = LatencySet::new(&PINGPONG_PHASES, 1_000_000_000, args.n as usize)
        .map_err(|e| ToolError::Daemon(e.to_string()))?;
    let ids: Vec<_> = PINGPONG_PHASES
        .iter()
        .map(|p| set.id(p).expect("named above"))
        .collect();

    // Meet the pong: descriptor (re-sent every 20 ms) until an accepting hello.
    let run_id = fuzzloop_rt::process::random_u64();
    let d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        run_id,
        period_ns: interval_ns,
        command_budget_ns: interval_ns / 2,
        n_outputs: 1,
        n_inputs: 1,
        ..Default::default()
    };
    if !meet_pong(&mut t, args, &stop, &d)? {
        return Ok(());
    }

    let cpu0 = fuzzloop_rt::process::cpu_times();
    let plan = WaitPlan::new(wait, args.spin_window);
    let start_ns = clock.now_ns() + 20 * interval_ns.max(1_000_000);
    // An echo later than this is lost: 0.9 periods when paced at the loop's period, at least
    // 1 ms when paced faster (the hot floor), so that its tail is measured, not cut off.
    let timeout_ns = (interval_ns * 9 / 10).max(1_000_000);
    let mut lost = 0;
    let mut k = 0;
    while k < total && !stop.requested() {
        let deadline = start_ns + k * interval_ns;
        sleep_then_spin_until(&clock, deadline, spin_ns);
        let mut y = PlantOutput {
            run_id,
            seq: k,
            t_plant_s: 0.0,
            deadline_ns: deadline,
            n_outputs: 1,
            n_inputs: 1,
            ..Default::default()
        };
        y.t_pub_ns = clock.now_ns();
        t.publish_output(&y).map_err(transport_err)?;
        let until = y.t_pub_ns + timeout_ns;
        loop {
            let r = t
                .wait_command(&clock, &plan, y.t_pub_ns, until)
                .map_err(transport_err)?;
            match r.value {
                Some(c) if c.seq == k && c.run_id == run_id => {
                    if k >= warmup {
                        let rtt = r.at_ns - y.t_pub_ns;
                        set.record(ids[0], deadline, rtt);
                        set.record(ids[1], deadline, rtt / 2);
                        // Two clocks: the stamps of the other side are not ours.
                        if !args.clocks_differ {
                            set.record(ids[2], deadline, c.t_recv_ns.saturating_sub(y.t_pub_ns));
                            set.record(ids[3], deadline, r.at_ns.saturating_sub(c.t_pub_ns));
                        }
                    }
                    break;
                }
                // A late echo of an earlier sample: not this one.
                Some(_) => {}
                None => {
                    if k >= warmup {
                        lost += 1;
                    }
                    break;
                }
            }
        }
        k += 1;
    }
    let wall_s = (clock.now_ns() - start_ns) as f64 * 1e-9;
    let cpu_pct = fuzzloop_rt::process::cpu_times().percent_since(&cpu0, wall_s);
    stop_pong(&mut t, run_id, total)?;
    drop(t);
    let summary = PeerSummary {
        schema_version: SCHEMA_VERSION,
        role: "ping".into(),
        recorded: set.get("rtt").map(|p| p.histogram().count()).unwrap_or(0),
        lost,
        rt,
        cpu_pct,
    };
    write_results(&path, &set, start_ns, &summary)
}

/// Meets the pong: publishes the descriptor `d` (re-sent every 20 ms) until a hello accepts
/// it. `false` when asked to stop first; an error after [`MEET_TIMEOUT_NS`].
fn meet_pong<T: PlantTransport>(
    t: &mut T,
    args: &BenchPeerArgs,
    stop: &Shutdown,
    d: &PlantDescriptor,
) -> Result<bool, ToolError> {
    let clock = MonotonicClock;
    let t0 = clock.now_ns();
    let mut sent = 0;
    loop {
        if stop.requested() {
            return Ok(false);
        }
        let now = clock.now_ns();
        if now - t0 > MEET_TIMEOUT_NS {
            return Err(ToolError::Daemon(format!(
                "bench-peer ping: no pong on {} loop `{}` within 15 s",
                args.transport, args.loop_name
            )));
        }
        if now >= sent {
            t.publish_descriptor(d).map_err(transport_err)?;
            sent = now + 20_000_000;
        }
        t.refresh().map_err(transport_err)?;
        if let Some(h) = t.receive_hello().map_err(transport_err)?
            && h.accepts(d.run_id)
            && t.controller_connected().map_err(transport_err)?
        {
            return Ok(true);
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// Tells the pong to stop: the sample `total` with `OUTPUT_FLAG_LAST`, re-sent up to three
/// times until echoed (a LAST that is lost would leave it waiting).
fn stop_pong<T: PlantTransport>(t: &mut T, run_id: u64, total: u64) -> Result<(), ToolError> {
    let clock = MonotonicClock;
    let last = PlantOutput {
        run_id,
        seq: total,
        flags: OUTPUT_FLAG_LAST,
        n_outputs: 1,
        n_inputs: 1,
        t_pub_ns: clock.now_ns(),
        ..Default::default()
    };
    for _ in 0..3 {
        t.publish_output(&last).map_err(transport_err)?;
        let now = clock.now_ns();
        let r = t
            .wait_command(
                &clock,
                &WaitPlan::new(WaitStrategy::Blocking, Duration::ZERO),
                now,
                now + 50_000_000,
            )
            .map_err(transport_err)?;
        if r.value.is_some_and(|c| c.seq == total) {
            break;
        }
    }
    Ok(())
}

fn pong(args: &BenchPeerArgs) -> Result<(), ToolError> {
    let _rt = set_up(args.core, args.rt)?;
    let wait = WaitStrategy::from(args.wait);
    let blocking = wait == WaitStrategy::Blocking;
    let mut t =
        open_controller(args.transport, &args.loop_name, blocking).map_err(transport_err)?;
    t.open_data().map_err(transport_err)?;
    let stop = Shutdown::install().map_err(|e| ToolError::Daemon(e.to_string()))?;
    let clock = MonotonicClock;
    let interval_ns = duration_ns(args.interval).max(1);
    let t0 = clock.now_ns();
    let d = loop {
        if stop.requested() {
            return Ok(());
        }
        if clock.now_ns() - t0 > MEET_TIMEOUT_NS {
            return Err(ToolError::Daemon(format!(
                "bench-peer pong: no ping on {} loop `{}` within 15 s",
                args.transport, args.loop_name
            )));
        }
        if let Some(d) = t.receive_descriptor().map_err(transport_err)? {
            break d;
        }
        std::thread::sleep(Duration::from_micros(500));
    };
    let hello = ControllerHello {
        protocol_version: PROTOCOL_VERSION,
        status: HELLO_ACCEPTED,
        run_id: d.run_id,
        controller_id: fuzzloop_rt::process::random_u64(),
        period_ns: d.period_ns,
        n_outputs: 1,
        n_inputs: 1,
        ..Default::default()
    };
    t.publish_hello(&hello).map_err(transport_err)?;

    let plan = WaitPlan::new(wait, args.spin_window);
    // Until the first sample the grid is unknown: spin (or block) for it.
    let first = WaitPlan::new(
        if blocking {
            WaitStrategy::Blocking
        } else {
            WaitStrategy::Spin
        },
        Duration::ZERO,
    );
    let mut expected: Option<u64> = None;
    // The ping's clock minus ours, with `--clocks-differ`: our receipt minus its publish stamp,
    // the least seen (the offset plus the least one-way latency); 0 on one clock.
    let mut skew: Option<i128> = None;
    let mut last_seen = clock.now_ns();
    loop {
        if stop.requested() {
            return Ok(());
        }
        let now = clock.now_ns();
        let r = match expected {
            Some(mut e) => {
                // The ping's grid: a grid point well past is not waited for.
                while e + interval_ns / 2 <= now {
                    e += interval_ns;
                }
                expected = Some(e);
                t.wait_output(&clock, &plan, e, e + interval_ns / 2)
            }
            None => t.wait_output(&clock, &first, now, now + 100_000_000),
        }
        .map_err(transport_err)?;
        let Some(y) = r.value else {
            let now = clock.now_ns();
            if expected.is_none() {
                // Our hello may have been sent before the ping listened: answer again.
                if t.receive_descriptor().map_err(transport_err)?.is_some() {
                    t.publish_hello(&hello).map_err(transport_err)?;
                }
            }
            if now - last_seen > MEET_TIMEOUT_NS || !t.peer_present().map_err(transport_err)? {
                return Ok(());
            }
            continue;
        };
        if y.run_id != d.run_id {
            continue;
        }
        let c = Command {
            run_id: y.run_id,
            seq: y.seq,
            t_recv_ns: r.at_ns,
            t_pub_ns: clock.now_ns(),
            n_inputs: 1,
            ..Default::default()
        };
        t.publish_command(&c).map_err(transport_err)?;
        last_seen = r.at_ns;
        if y.flags & OUTPUT_FLAG_LAST != 0 {
            return Ok(());
        }
        let seen = r.at_ns as i128 - y.t_pub_ns as i128;
        let skew_ns = if args.clocks_differ {
            *skew.insert(skew.map_or(seen, |s| s.min(seen)))
        } else {
            0
        };
        expected = Some(((y.deadline_ns + interval_ns) as i128 + skew_ns).max(0) as u64);
    }
}

/// The plant's late tolerance (a deadline passed by at most this much is fired late, not
/// skipped), as in `plant-daemon`.
const LATE_TOLERANCE_NS: u64 = 5_000;

/// The timer peer of the baseline ([`super::baseline`]): both timer modes, then the log.
pub fn timer_peer(args: &BenchPeerArgs) -> Result<(), ToolError> {
    let path = args.out.clone().ok_or_else(|| {
        ToolError::Usage("fuzzloop-bench-peer --role timer: --out is required".into())
    })?;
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
        schema_version: SCHEMA_VERSION,
        role: "timer".into(),
        recorded: set.get("wake").map(|p| p.histogram().count()).unwrap_or(0),
        lost: overruns,
        rt,
        cpu_pct: fuzzloop_rt::process::cpu_times().percent_since(&cpu0, wall_s),
    };
    write_results(&path, &set, start_ns, &summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_reads_back_with_its_schema_version_checked() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-peer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ping.json");
        let s = PeerSummary {
            schema_version: SCHEMA_VERSION,
            role: "ping".into(),
            recorded: 10,
            lost: 1,
            ..Default::default()
        };
        std::fs::write(&path, serde_json::to_string_pretty(&s).unwrap()).unwrap();
        assert_eq!(PeerSummary::read(&path).unwrap(), s);
        let text = serde_json::to_string(&PeerSummary {
            schema_version: 7,
            ..s
        })
        .unwrap();
        std::fs::write(&path, text).unwrap();
        let e = PeerSummary::read(&path).unwrap_err().to_string();
        assert!(e.contains("schema_version 7"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
