//! What the controller node writes into its run directory, after the loop: `controller.csv` (one
//! row per answered sample, stored during the loop in [`ControllerRows`], preallocated),
//! `controller.hlog` (the interval log of `y_oneway` and `compute`) and `controller.json`
//! ([`ControllerSummary`]).

use std::collections::BTreeMap;
use std::io::Write;

use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_rt::memory::prefault;
use fuzzloop_rt::process::CpuTimes;
use serde::Serialize;

/// The rows of `controller.csv`, stored during the loop in memory allocated before it.
///
/// Row k: the sample's seq and t, y_r(t), y as received, x̂ as the controller had it when it
/// computed the command (before the step), and the command v it computed.
#[derive(Debug, Clone)]
pub struct ControllerRows {
    n: usize,
    n_xhat: usize,
    width: usize,
    seq: Vec<u64>,
    values: Vec<f64>,
    dropped: u64,
}

impl ControllerRows {
    /// Room for `capacity` rows of a controller with `n` outputs and `n_xhat` estimates.
    pub fn new(n: usize, n_xhat: usize, capacity: usize) -> Self {
        let width = 1 + 3 * n + n_xhat;
        let mut rows = ControllerRows {
            n,
            n_xhat,
            width,
            seq: Vec::with_capacity(capacity),
            values: Vec::with_capacity(capacity * width),
            dropped: 0,
        };
        // Mapped now, not by page faults in the loop (and RSS stays flat through the run).
        prefault(&mut rows.seq);
        prefault(&mut rows.values);
        rows
    }

    /// The bytes one row takes (its share of the memory reserved before the loop).
    pub fn bytes_per_row(&self) -> usize {
        std::mem::size_of::<u64>() + self.width * std::mem::size_of::<f64>()
    }

    /// Appends a row; allocates nothing. A row beyond the capacity is counted, not stored.
    #[inline]
    pub fn push(&mut self, seq: u64, t: f64, yr: &[f64], y: &[f64], xhat: &[f64], v: &[f64]) {
        if self.seq.len() == self.seq.capacity() {
            self.dropped += 1;
            return;
        }
        self.seq.push(seq);
        self.values.push(t);
        self.values.extend_from_slice(&yr[..self.n]);
        self.values.extend_from_slice(&y[..self.n]);
        self.values.extend_from_slice(&xhat[..self.n_xhat]);
        self.values.extend_from_slice(&v[..self.n]);
    }

    /// The number of rows stored.
    pub fn len(&self) -> usize {
        self.seq.len()
    }

    /// No rows yet.
    pub fn is_empty(&self) -> bool {
        self.seq.is_empty()
    }

    /// Rows that did not fit (the plant ran longer than `--duration` said).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Writes the CSV: header `seq,t,yr1..,y1..,xh11..,v1..`, floats in Rust's shortest
    /// round-trip form. `orders` names the x̂ columns (`xh11`, `xh12`, `xh21`, ..).
    pub fn write_csv<W: Write + ?Sized>(
        &self,
        out: &mut W,
        orders: &[usize],
    ) -> std::io::Result<()> {
        let mut header = vec!["seq".to_string(), "t".to_string()];
        header.extend((1..=self.n).map(|i| format!("yr{i}")));
        header.extend((1..=self.n).map(|i| format!("y{i}")));
        for (i, &m) in orders.iter().enumerate() {
            header.extend((1..=m).map(|j| format!("xh{}{j}", i + 1)));
        }
        header.extend((1..=self.n).map(|i| format!("v{i}")));
        writeln!(out, "{}", header.join(","))?;
        for (r, seq) in self.seq.iter().enumerate() {
            write!(out, "{seq}")?;
            for v in &self.values[r * self.width..(r + 1) * self.width] {
                write!(out, ",{v}")?;
            }
            writeln!(out)?;
        }
        Ok(())
    }
}

/// Why the run stopped early: `{"reason", "t_s"}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aborted {
    /// What happened (`protocol_mismatch: ...`, `plant_gone: ...`, `plant_timeout: ...`).
    pub reason: String,
    /// Plant time at which it happened (of the last sample seen; 0 before the first).
    pub t_s: f64,
}

/// `controller.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerSummary {
    /// `"controller"`.
    pub role: &'static str,
    /// The plant's run id from the accepted (or refused) descriptor; 0 without one. After a new
    /// plant was picked up, the latest.
    pub run_id: u64,
    /// Every plant run accepted, in order (more than one after a plant was restarted).
    pub run_ids: Vec<u64>,
    /// This controller's random id (sent in its hello).
    pub controller_id: u64,
    /// `"run"` or `"lockstep"` (the plant's descriptor decides).
    pub mode: &'static str,
    /// Samples answered (rows written).
    pub ticks: u64,
    /// T in seconds.
    pub period_s: f64,
    /// The controller's view of late commands: commands it published after the plant's command
    /// deadline (`deadline_ns + command_budget_ns`), which the plant cannot have applied. The
    /// plant's own count (plant.json) is the authority.
    pub late_commands: u64,
    /// The controller's view of overruns: sequence numbers it never received (gaps).
    pub overruns: u64,
    /// Samples dropped unanswered because a newer one was already queued.
    pub superseded: u64,
    /// Samples rejected without touching the controller, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// The latency phases `y_oneway`, `compute`.
    pub latency_ns: BTreeMap<String, Percentiles>,
    /// What was granted of the RT settings.
    pub rt: RtReport,
    /// CPU time of the process (getrusage).
    pub cpu_s: CpuTimes,
    /// Wall time from the start of the handshake to the end of the loop, in seconds.
    pub wall_s: f64,
    /// CPU time over wall time from the first sample to the end of the loop, in % of one core.
    pub cpu_pct: f64,
    /// Aggregated faults, one entry per kind (`bad_sample`, `plant_lost`), as contract.md's
    /// `faults`.
    pub faults: Vec<serde_json::Value>,
    /// Every trip of the watchdog kept: tick, last seq, what the transport said about the plant
    /// (`peer`: dead, alive, gone, unknown), the seq it resumed at, a new plant's run id.
    pub watchdog: Vec<serde_json::Value>,
    /// Set when the run stopped early.
    pub aborted: Option<Aborted>,
    /// The controller's discretization (`semi-implicit`, `rosenbrock`).
    pub method: String,
    /// The plant's name from its descriptor.
    pub plant: Option<String>,
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// The transport (`iceoryx2`).
    pub transport: &'static str,
    /// How the controller waited for y.
    pub wait: String,
    /// Rows that did not fit the preallocated recording.
    pub rows_dropped: u64,
    /// The memory the loop's recording takes per tick, in bytes: a trace row plus one raw
    /// latency sample per phase, all reserved and pre-faulted before the first tick (so RSS does
    /// not grow with the run; `fuzzloop soak` checks it).
    pub recording_bytes_per_tick: u64,
    /// The signal that stopped the run, if one did.
    pub stopped_by: Option<String>,
}

pub use fuzzloop_rt::out_dir::write_file;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_write_as_csv_and_count_what_does_not_fit() {
        let mut rows = ControllerRows::new(2, 4, 1);
        rows.push(
            3,
            0.003,
            &[0.5, 0.25],
            &[0.2, 0.1],
            &[1.0, 2.0, 3.0, 4.0],
            &[-1.5, 2.0],
        );
        rows.push(4, 0.004, &[0.0; 2], &[0.0; 2], &[0.0; 4], &[0.0; 2]);
        assert_eq!((rows.len(), rows.dropped()), (1, 1));
        let mut out = Vec::new();
        rows.write_csv(&mut out, &[2, 2]).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,yr1,yr2,y1,y2,xh11,xh12,xh21,xh22,v1,v2\n3,0.003,0.5,0.25,0.2,0.1,1,2,3,4,-1.5,2\n"
        );
    }
}
