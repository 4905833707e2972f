//! The stall floor, in the style of hwlatdetect and jitterdebugger: what no loop on this machine
//! can beat.
//!
//! One thread per loop core, pinned, reads `CLOCK_MONOTONIC` in a tight loop and records the gap
//! between consecutive reads in a histogram (ns). A gap much longer than a clock read (~20–50 ns)
//! is time the core was taken away: an interrupt, the hypervisor running something else, another
//! task. The bench measures each loop core alone and then both at once (the loop's case: two
//! daemons on two cores); `fuzzloop run` measures both at once for 2 s before its run.
//!
//! bench.json's `stall_floor` (contract.md, Additions):
//! `{"core<N>": {"gaps": P, "per_s_over": {"20us": .., "100us": .., "500us": ..}}, "both": {..}}`.
//! `per_s_over` counts the gaps at or above each threshold per second of the measurement; for
//! `both` it counts the gaps of either core (a loop misses its deadline when either daemon
//! stalls), per second of wall time. Beside the three fixed thresholds it has the command
//! deadline's (`command_deadline`·T, e.g. `500us` at 1 kHz; the same key when they coincide),
//! the figure a loop's late commands per second are held against.
//!
//! The spinning thread allocates nothing while it spins: its histogram is sized before (1 ns to
//! 10 s, 3 significant digits) and cannot resize.

use std::collections::BTreeMap;
use std::sync::{Arc, Barrier};
use std::time::Duration;

use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::Percentiles;
use serde::Serialize;

use super::hist::{self, Hist};
use crate::error::ToolError;

/// The fixed thresholds of `per_s_over`.
pub const THRESHOLDS: [Duration; 3] = [
    Duration::from_micros(20),
    Duration::from_micros(100),
    Duration::from_micros(500),
];

/// The longest gap the histogram holds (longer ones are clamped to it).
const MAX_GAP_NS: u64 = 10_000_000_000;

/// One entry of `stall_floor`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FloorEntry {
    /// The gaps between consecutive clock reads, ns.
    pub gaps: Percentiles,
    /// Gaps at or above each threshold (`20us`, `100us`, `500us`, and the command deadline's),
    /// per second.
    pub per_s_over: BTreeMap<String, f64>,
}

/// A measured floor: one histogram per spinning thread, and how long they spun.
#[derive(Debug, Clone)]
pub struct Measured {
    /// The cores, in order.
    pub cores: Vec<usize>,
    /// Each core's gaps.
    pub hists: Vec<Hist>,
    /// The wall time the threads spun, s.
    pub seconds: f64,
}

impl Measured {
    /// All the threads' gaps in one histogram.
    pub fn merged(&self) -> Hist {
        let mut acc = hist::empty();
        for h in &self.hists {
            hist::add(&mut acc, h);
        }
        acc
    }

    /// Gaps ≥ `threshold` on any of the cores, per second.
    pub fn per_s_over(&self, threshold: Duration) -> f64 {
        let n: u64 = self.hists.iter().map(|h| over(h, threshold)).sum();
        if self.seconds > 0.0 {
            n as f64 / self.seconds
        } else {
            0.0
        }
    }

    /// The entry of all the cores together, with `deadline` among the thresholds.
    pub fn entry(&self, deadline: Option<Duration>) -> FloorEntry {
        let mut per_s_over = BTreeMap::new();
        for t in THRESHOLDS.iter().copied().chain(deadline) {
            per_s_over.insert(format_duration(t), self.per_s_over(t));
        }
        FloorEntry {
            gaps: hist::percentiles(&self.merged()),
            per_s_over,
        }
    }
}

/// The gaps of `h` at or above `threshold`.
pub fn over(h: &Hist, threshold: Duration) -> u64 {
    let t = fuzzloop_rt::clock::duration_ns(threshold).max(1);
    if h.is_empty() || h.max() < t {
        return 0;
    }
    h.count_between(t, h.max())
}

/// Spins one thread pinned to each of `cores`, all at once, for `duration`; returns their gap
/// histograms. A core that cannot be pinned is an error naming it.
pub fn measure(cores: &[usize], duration: Duration) -> Result<Measured, ToolError> {
    let barrier = Arc::new(Barrier::new(cores.len()));
    let handles: Vec<_> = cores
        .iter()
        .map(|&core| {
            let barrier = barrier.clone();
            std::thread::Builder::new()
                .name(format!("floor-{core}"))
                .spawn(move || spin(core, duration, &barrier))
                .map_err(|e| ToolError::Daemon(format!("cannot start a floor thread: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let mut hists = Vec::new();
    let mut seconds: f64 = 0.0;
    for h in handles {
        let (hist, s) = h
            .join()
            .map_err(|_| ToolError::Daemon("a floor thread panicked".into()))??;
        hists.push(hist);
        seconds = seconds.max(s);
    }
    Ok(Measured {
        cores: cores.to_vec(),
        hists,
        seconds,
    })
}

fn spin(core: usize, duration: Duration, barrier: &Barrier) -> Result<(Hist, f64), ToolError> {
    let pinned = fuzzloop_rt::affinity::pin_to_core(core)
        .map_err(|e| ToolError::Daemon(format!("stall floor: core {core}: {e}")));
    // Every thread reaches the barrier, pinned or not, so that none waits forever.
    barrier.wait();
    pinned?;
    let mut h: Hist = hdrhistogram::Histogram::new_with_bounds(1, MAX_GAP_NS, 3)
        .map_err(|e| ToolError::Daemon(format!("stall floor histogram: {e}")))?;
    h.auto(false);
    let span = fuzzloop_rt::clock::duration_ns(duration);
    let start = monotonic_ns();
    let end = start + span;
    let mut prev = start;
    loop {
        let now = monotonic_ns();
        // Cannot fail: the value is clamped into the histogram's range.
        let _ = h.record((now - prev).clamp(1, MAX_GAP_NS));
        prev = now;
        if now >= end {
            break;
        }
    }
    Ok((h, (prev - start) as f64 * 1e-9))
}

/// The bench's floor: each core alone for `each`, then all of them at once for `each`.
/// Returns `stall_floor` (keys `core<N>`, `both`) and the measurement of `both`.
pub fn bench_floor(
    cores: &[usize],
    each: Duration,
    deadline: Duration,
) -> Result<(BTreeMap<String, FloorEntry>, Measured), ToolError> {
    let mut out = BTreeMap::new();
    for &c in cores {
        let m = measure(&[c], each)?;
        out.insert(format!("core{c}"), m.entry(Some(deadline)));
    }
    let both = measure(cores, each)?;
    out.insert("both".to_string(), both.entry(Some(deadline)));
    Ok((out, both))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_floor_has_gaps_and_rates_that_fall_with_the_threshold() {
        let core = *fuzzloop_rt::affinity::available_cores().last().unwrap();
        let m = measure(&[core], Duration::from_millis(50)).unwrap();
        assert_eq!(m.hists.len(), 1);
        assert!(m.seconds >= 0.05 && m.seconds < 1.0, "{}", m.seconds);
        let e = m.entry(Some(Duration::from_micros(250)));
        assert!(e.gaps.count > 1000, "{:?}", e.gaps);
        assert!(e.gaps.p50 <= e.gaps.p99 && e.gaps.p99 <= e.gaps.max);
        let keys: Vec<&str> = e.per_s_over.keys().map(String::as_str).collect();
        assert_eq!(keys, ["100us", "20us", "250us", "500us"]);
        let r = |k: &str| e.per_s_over[k];
        assert!(r("20us") >= r("100us") && r("100us") >= r("250us") && r("250us") >= r("500us"));
        assert!(r("20us").is_finite());
    }
}
