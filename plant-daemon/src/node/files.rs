//! What the plant node writes into its run directory, after the loop: `plant.csv` (one row per
//! tick, stored during the loop in [`PlantRows`], preallocated), `plant.hlog` (the HdrHistogram
//! interval log of its latency phases) and `plant.json` ([`PlantSummary`]).

use std::collections::BTreeMap;
use std::io::Write;

use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_rt::memory::prefault;
use fuzzloop_rt::process::CpuTimes;
use serde::Serialize;

/// The rows of `plant.csv`, stored during the loop in memory allocated before it.
///
/// Row k holds, for tick k: y_k and x_k before the plant advances, the command v actually held
/// over [t_k, t_{k+1}], u = DZ(v), and whether v is the previous command held because the answer
/// to sample k was late (or sample k was never published: a skipped tick).
#[derive(Debug, Clone)]
pub struct PlantRows {
    n: usize,
    n_states: usize,
    width: usize,
    seq: Vec<u64>,
    late: Vec<bool>,
    values: Vec<f64>,
}

impl PlantRows {
    /// Room for `capacity` rows of a plant with `n` inputs/outputs and `n_states` states.
    pub fn new(n: usize, n_states: usize, capacity: usize) -> Self {
        let width = 1 + n + n_states + 2 * n;
        let mut rows = PlantRows {
            n,
            n_states,
            width,
            seq: Vec::with_capacity(capacity),
            late: Vec::with_capacity(capacity),
            values: Vec::with_capacity(capacity * width),
        };
        // Mapped now, not by page faults in the loop (and RSS stays flat through the run).
        prefault(&mut rows.seq);
        prefault(&mut rows.late);
        prefault(&mut rows.values);
        rows
    }

    /// The bytes one row takes (its share of the memory reserved before the loop).
    pub fn bytes_per_row(&self) -> usize {
        std::mem::size_of::<u64>()
            + std::mem::size_of::<bool>()
            + self.width * std::mem::size_of::<f64>()
    }

    /// Appends a row; allocates nothing. Returns false (and stores nothing) when full.
    #[inline]
    pub fn push(
        &mut self,
        seq: u64,
        t: f64,
        y: &[f64],
        x: &[f64],
        v: &[f64],
        u: &[f64],
        late: bool,
    ) -> bool {
        if self.seq.len() == self.seq.capacity() {
            return false;
        }
        self.seq.push(seq);
        self.late.push(late);
        self.values.push(t);
        self.values.extend_from_slice(&y[..self.n]);
        self.values.extend_from_slice(&x[..self.n_states]);
        self.values.extend_from_slice(&v[..self.n]);
        self.values.extend_from_slice(&u[..self.n]);
        true
    }

    /// The number of rows.
    pub fn len(&self) -> usize {
        self.seq.len()
    }

    /// No rows yet.
    pub fn is_empty(&self) -> bool {
        self.seq.is_empty()
    }

    /// Writes the CSV: header `seq,t,y1..,x11..,v1..,u1..,late`, floats in Rust's shortest
    /// round-trip form.
    pub fn write_csv<W: Write + ?Sized>(
        &self,
        out: &mut W,
        state_names: &[String],
    ) -> std::io::Result<()> {
        let mut header = vec!["seq".to_string(), "t".to_string()];
        header.extend((1..=self.n).map(|i| format!("y{i}")));
        header.extend(state_names.iter().cloned());
        header.extend((1..=self.n).map(|i| format!("v{i}")));
        header.extend((1..=self.n).map(|i| format!("u{i}")));
        header.push("late".into());
        writeln!(out, "{}", header.join(","))?;
        for (r, (seq, late)) in self.seq.iter().zip(&self.late).enumerate() {
            write!(out, "{seq}")?;
            for v in &self.values[r * self.width..(r + 1) * self.width] {
                write!(out, ",{v}")?;
            }
            writeln!(out, ",{}", u8::from(*late))?;
        }
        Ok(())
    }
}

/// Why the run stopped early: `{"reason", "t_s"}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aborted {
    /// What happened (`protocol_mismatch: ...`, `plant state x11 is not finite (NaN)`).
    pub reason: String,
    /// Plant time at which it happened.
    pub t_s: f64,
}

/// `plant.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlantSummary {
    /// `"plant"`.
    pub role: &'static str,
    /// The run id drawn at start (0 if the node stopped before drawing it).
    pub run_id: u64,
    /// `"run"` or `"lockstep"`.
    pub mode: &'static str,
    /// Rows written (ticks run, skipped ones included).
    pub ticks: u64,
    /// Ticks the run was asked for.
    pub ticks_planned: u64,
    /// T in seconds.
    pub period_s: f64,
    /// Ticks whose command did not arrive in time; the previous command was held.
    pub late_commands: u64,
    /// Grid points skipped by the ticker because the previous tick overran them.
    pub overruns: u64,
    /// Commands that arrived after their tick and were discarded (not a fault).
    pub stale_commands: u64,
    /// Commands rejected and never applied, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// The latency phases `wake`, `v_oneway`, `control_delay`.
    pub latency_ns: BTreeMap<String, Percentiles>,
    /// What was granted of the RT settings.
    pub rt: RtReport,
    /// CPU time of the process (getrusage).
    pub cpu_s: CpuTimes,
    /// Wall time from the start of the handshake to the end of the loop, in seconds.
    pub wall_s: f64,
    /// Aggregated faults, one entry per kind (`bad_sample`, `controller_lost`), as contract.md's
    /// `faults`.
    pub faults: Vec<serde_json::Value>,
    /// Every trip of the watchdog kept: tick, last valid tick, `ticks_to_safe`, what the
    /// transport said about the controller (`peer`: dead, alive, gone, unknown), recovery tick.
    pub watchdog: Vec<serde_json::Value>,
    /// The controllers that answered this plant (their `controller_id`s, in order): more than one
    /// after a controller was restarted.
    pub controller_ids: Vec<u64>,
    /// Set when the run stopped early.
    pub aborted: Option<Aborted>,
    /// The plant model's name.
    pub plant: String,
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// The transport (`iceoryx2`).
    pub transport: &'static str,
    /// How the plant waited for its commands.
    pub wait: String,
    /// The late tolerance of the ticker (ns): a deadline missed by at most this is fired late,
    /// not skipped.
    pub late_tolerance_ns: u64,
    /// The memory the loop's recording takes per tick, in bytes: a trace row plus one raw
    /// latency sample per phase, all reserved and pre-faulted before the first tick (so RSS does
    /// not grow with the run; `fuzzloop soak` checks it).
    pub recording_bytes_per_tick: u64,
    /// The signal that stopped the run, if one did (`SIGINT`, `SIGTERM`).
    pub stopped_by: Option<String>,
}

pub use fuzzloop_rt::out_dir::write_file;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_write_as_csv_and_stop_at_capacity() {
        let mut rows = PlantRows::new(1, 2, 2);
        let cap = rows.values.capacity();
        assert!(rows.push(0, 0.0, &[0.2], &[0.2, 0.3], &[1.5], &[1.0], false));
        assert!(rows.push(1, 0.001, &[0.25], &[0.25, 0.1], &[1.5], &[1.0], true));
        assert!(!rows.push(2, 0.002, &[0.0], &[0.0, 0.0], &[0.0], &[0.0], false));
        assert_eq!(rows.values.capacity(), cap, "no reallocation");
        let mut out = Vec::new();
        rows.write_csv(&mut out, &["x11".into(), "x12".into()])
            .unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,y1,x11,x12,v1,u1,late\n0,0,0.2,0.2,0.3,1.5,1,0\n1,0.001,0.25,0.25,0.1,1.5,1,1\n"
        );
    }
}
