//! `report.json`: the summary of a run, with every field of contract.md.
//!
//! `sim` fills the common fields; the run-only fields (`latency_ns`, `late_commands`, `overruns`,
//! `rt`, `faults`) are `Option`s, left out of the JSON when `None`, and filled by `run`, `lockstep`
//! and `external`. `example`, `observer` and `aborted` are always written, as `null` when absent.
//! Errors over the window that has no samples (a run aborted before it) are written as `null`.
//! `aborted` and `faults` are the daemons' own types ([`fuzzloop_faults`]): a reason is an
//! [`AbortReason`] (contract.md's string, `plant_gone: ...`), a fault kind a [`FaultKind`].
//! Every report carries [`SCHEMA_VERSION`] at its top level (contract.md, "JSON files").

use crate::runner::trace::{Trace, TraceLayout};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why and when a run stopped early (`"aborted": {"reason", "t_s"}`), and one aggregated
/// `faults` entry: the types plant.json and controller.json carry, so that report.json's are
/// the same.
pub use fuzzloop_faults::{AbortReason, Aborted, Fault, FaultKind};

/// The `schema_version` of report.json (contract.md, "JSON files").
pub const SCHEMA_VERSION: u32 = 1;

/// The whole of `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `sim`, `run`, `lockstep` or `external`.
    pub mode: String,
    /// `example1`.. for a built-in config, `None` (null) for a `--config` file.
    pub example: Option<String>,
    /// The config's path, or the built-in name.
    pub config: String,
    /// The config's `name` field.
    #[serde(default)]
    pub name: String,
    /// The controller's discretization (`semi-implicit`, `rosenbrock`).
    pub method: String,
    /// The period T in seconds.
    pub period_s: f64,
    /// The planned duration in seconds.
    pub duration_s: f64,
    /// The planned number of ticks N = duration / T.
    pub ticks: u64,
    /// The ticks actually run (less than `ticks` when aborted).
    #[serde(default)]
    pub ticks_run: u64,
    /// The window the error figures are over: the last half of the run, [D/2, D].
    pub window_s: [f64; 2],
    /// Every state stayed finite and within ±`bound`.
    pub bounded: bool,
    /// The bound used for `bounded`.
    #[serde(default)]
    pub bound: f64,
    /// Tracking error per output over the window.
    pub outputs: Vec<OutputStats>,
    /// Observer error per state over the window; `None` without the true state.
    pub observer: Option<Vec<ObserverStats>>,
    /// Command magnitude per input over the window.
    pub commands: Vec<CommandStats>,
    /// Why and when the run stopped early, or `None`.
    pub aborted: Option<Aborted>,
    /// Wall-clock seconds the run took (informative; not a test criterion).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_time_s: Option<f64>,
    /// Run only: latency percentiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_ns: Option<Latencies>,
    /// Run only: commands that arrived after their tick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub late_commands: Option<u64>,
    /// Run only: ticks whose deadline passed before the loop was ready.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overruns: Option<u64>,
    /// Run only: the real-time settings in force.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt: Option<RtReport>,
    /// Run only: faults, one entry per kind.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults: Option<Vec<Fault>>,
    /// Run only (an addition to contract.md): the loop name the daemons met on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_name: Option<String>,
    /// Run only (an addition): the controller's wait strategy (`predict`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wait: Option<String>,
    /// Run only (an addition): the transport the daemons met over (`iceoryx2`, `udp`, `uds`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transport: Option<String>,
    /// Run only (an addition): each daemon's exit, CPU time and rejections.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub daemons: Option<Daemons>,
}

/// Tracking error of one output over the window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputStats {
    /// `y1`, `y2`, ...
    pub name: String,
    /// max |y_i - y_{i,r}|.
    pub max_abs_err: Option<f64>,
    /// sqrt(mean (y_i - y_{i,r})²).
    pub rms_err: Option<f64>,
}

/// Observer error of one state over the window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObserverStats {
    /// `x11`, `x12`, ...
    pub name: String,
    /// max |x - x̂|.
    pub max_abs_err: Option<f64>,
}

/// Command magnitude of one input over the window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandStats {
    /// `v1`, `v2`, ...
    pub name: String,
    /// max |v_i|.
    pub max_abs: Option<f64>,
    /// Ticks on which the actuator limit of this input clipped the command (only with a
    /// `[[controller.actuator]]` limit; `sim` counts them, `run` takes controller.json's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limited_ticks: Option<u64>,
}

/// Latency percentiles in integer nanoseconds (`P` in contract.md): the loop machinery's own type,
/// so that the daemons' summaries and this report agree field for field.
pub use fuzzloop_rt::latency::Percentiles;

/// The `rt` object: the cores and the RT settings granted (and refused), merged over both daemons.
pub use fuzzloop_rt::affinity::RtReport;

/// The CPU time of a process (`{"user", "system"}` seconds).
pub use fuzzloop_rt::process::CpuTimes;

/// The latencies of a two-process run, per phase. The one-way phases are `null` when the
/// daemons' transport cannot show one clock at both ends (zenoh: they may be two hosts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Latencies {
    /// Wake-up lateness after the deadline (plant).
    pub wake: Percentiles,
    /// Plant to controller, one way: plant publish → controller receive (`null` across clocks).
    pub y_oneway: Option<Percentiles>,
    /// The controller's step.
    pub compute: Percentiles,
    /// Controller to plant, one way: controller publish → plant receive (`null` across clocks).
    pub v_oneway: Option<Percentiles>,
    /// From the deadline t_k until the plant holds the command that answers sample k.
    pub control_delay: Percentiles,
}

impl Latencies {
    /// The phases as (name, percentiles), in contract.md's order (`None`: not measured, a
    /// one-way phase across two clocks).
    pub fn phases(&self) -> [(&'static str, Option<&Percentiles>); 5] {
        [
            ("wake", Some(&self.wake)),
            ("y_oneway", self.y_oneway.as_ref()),
            ("compute", Some(&self.compute)),
            ("v_oneway", self.v_oneway.as_ref()),
            ("control_delay", Some(&self.control_delay)),
        ]
    }

    /// Takes each phase from `by_name` (missing phases stay empty, count 0; a missing one-way
    /// phase is `None`: the daemons wrote it `null`).
    pub fn from_map(by_name: &std::collections::BTreeMap<String, Percentiles>) -> Self {
        let get = |k: &str| by_name.get(k).copied().unwrap_or_default();
        Latencies {
            wake: get("wake"),
            y_oneway: by_name.get("y_oneway").copied(),
            compute: get("compute"),
            v_oneway: by_name.get("v_oneway").copied(),
            control_delay: get("control_delay"),
        }
    }
}

/// What `fuzzloop run` knows about one of its daemons (an addition to contract.md's fields, under
/// `daemons.plant` and `daemons.controller`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct DaemonReport {
    /// How the process ended, as the parent saw it: `exit status 0`, `killed by signal 9
    /// (SIGKILL)`, or `not started`.
    pub exit: String,
    /// The exit code, when it exited (not when a signal killed it).
    pub exit_code: Option<i32>,
    /// The process id it ran as.
    pub pid: Option<u32>,
    /// CPU time of the process: the daemon's own figure (getrusage at the end of its loop), or,
    /// when it wrote none, what the parent's `wait4` reported.
    pub cpu_s: CpuTimes,
    /// `cpu_s` over `wall_s`, in % of one core.
    pub cpu_pct: Option<f64>,
    /// The daemon's wall time (handshake to end of loop; the process lifetime if it wrote no
    /// summary), in seconds.
    pub wall_s: Option<f64>,
    /// Its rows in plant.csv / controller.csv.
    pub ticks: u64,
    /// Samples or commands it rejected, by reason.
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// Its own `aborted`, if it stopped early.
    pub aborted: Option<Aborted>,
    /// The files it wrote that the merge read (`plant.csv`, ...); a missing one is not listed.
    pub files: Vec<String>,
    /// Its stderr, captured (`plant.log`).
    pub log: String,
}

/// The two daemons of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Daemons {
    /// `plant-daemon`.
    pub plant: DaemonReport,
    /// `controller-daemon`.
    pub controller: DaemonReport,
}

/// The parts of a report that do not come from the trace.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// `sim`, `run`, ...
    pub mode: String,
    /// The built-in example's name, or `None`.
    pub example: Option<String>,
    /// The config's path or built-in name.
    pub config: String,
    /// The config's `name`.
    pub name: String,
    /// The controller's method.
    pub method: String,
    /// T in seconds.
    pub period_s: f64,
    /// The planned duration in seconds.
    pub duration_s: f64,
    /// The planned number of ticks.
    pub ticks: u64,
    /// The state bound.
    pub bound: f64,
}

/// Max |·| and RMS over the samples an iterator gives; `None` for no samples.
fn max_rms(values: impl Iterator<Item = f64>) -> (Option<f64>, Option<f64>) {
    let (mut max, mut sum2, mut n) = (0.0f64, 0.0f64, 0usize);
    for e in values {
        max = if e.abs() > max || e.is_nan() {
            e.abs()
        } else {
            max
        };
        sum2 += e * e;
        n += 1;
    }
    if n == 0 {
        (None, None)
    } else {
        (Some(max), Some((sum2 / n as f64).sqrt()))
    }
}

impl Report {
    /// Builds the report of a run from its trace: error figures over the last half of the planned
    /// duration, `bounded` unless `aborted`.
    pub fn from_trace(
        info: &RunInfo,
        layout: &TraceLayout,
        trace: &Trace,
        aborted: Option<Aborted>,
    ) -> Report {
        let window = [info.duration_s / 2.0, info.duration_s];
        // Half a period of slack so that t = D/2 computed as k·T is inside the window.
        let in_window = |r: &&[f64]| r[layout.t()] >= window[0] - 0.5 * info.period_s;
        let outputs = (0..layout.n())
            .map(|i| {
                let (max_abs_err, rms_err) = max_rms(
                    trace
                        .rows()
                        .filter(in_window)
                        .map(|r| r[layout.y(i)] - r[layout.yr(i)]),
                );
                OutputStats {
                    name: format!("y{}", i + 1),
                    max_abs_err,
                    rms_err,
                }
            })
            .collect();
        let observer = layout.true_state.then(|| {
            layout
                .state_suffixes()
                .into_iter()
                .enumerate()
                .map(|(k, s)| {
                    let xc = layout.x(k).unwrap_or(0);
                    let (max_abs_err, _) = max_rms(
                        trace
                            .rows()
                            .filter(in_window)
                            .map(|r| r[xc] - r[layout.xh(k)]),
                    );
                    ObserverStats {
                        name: format!("x{s}"),
                        max_abs_err,
                    }
                })
                .collect()
        });
        let commands = (0..layout.n())
            .map(|i| CommandStats {
                name: format!("v{}", i + 1),
                max_abs: max_rms(trace.rows().filter(in_window).map(|r| r[layout.v(i)])).0,
                limited_ticks: None,
            })
            .collect();
        Report {
            schema_version: SCHEMA_VERSION,
            mode: info.mode.clone(),
            example: info.example.clone(),
            config: info.config.clone(),
            name: info.name.clone(),
            method: info.method.clone(),
            period_s: info.period_s,
            duration_s: info.duration_s,
            ticks: info.ticks,
            ticks_run: trace.len() as u64,
            window_s: window,
            bounded: aborted.is_none(),
            bound: info.bound,
            outputs,
            observer,
            commands,
            aborted,
            wall_time_s: None,
            latency_ns: None,
            late_commands: None,
            overruns: None,
            rt: None,
            faults: None,
            loop_name: None,
            wait: None,
            transport: None,
            daemons: None,
        }
    }

    /// The output figures for `y{i}` (1-based name).
    pub fn output(&self, name: &str) -> Option<&OutputStats> {
        self.outputs.iter().find(|o| o.name == name)
    }

    /// Writes the report as pretty JSON.
    pub fn write_file(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        fuzzloop_rt::out_dir::write_file(path, |w| writeln!(w, "{text}"))
    }
}

/// Writes a run's `trace.csv` and `report.json` into `dir` (`sim`, `run`, `run --plant
/// external`); returns their paths. report.json first, so that a trace that cannot be written
/// still leaves the report; each under a temporary name and renamed, so neither is ever cut.
pub fn write_trace_and_report(
    dir: &std::path::Path,
    trace: &crate::runner::trace::Trace,
    report: &Report,
) -> Result<[std::path::PathBuf; 2], crate::error::ToolError> {
    let report_path = dir.join("report.json");
    report
        .write_file(&report_path)
        .map_err(|e| crate::error::ToolError::io(&report_path, e))?;
    let trace_path = dir.join("trace.csv");
    fuzzloop_rt::out_dir::write_file(&trace_path, |w| trace.write_csv(w))
        .map_err(|e| crate::error::ToolError::io(&trace_path, e))?;
    Ok([trace_path, report_path])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> RunInfo {
        RunInfo {
            mode: "sim".into(),
            example: Some("example1".into()),
            config: "example1".into(),
            name: "example1".into(),
            method: "semi-implicit".into(),
            period_s: 0.5,
            duration_s: 4.0,
            ticks: 8,
            bound: 1e6,
        }
    }

    #[test]
    fn window_statistics_and_json_shape() {
        let layout = TraceLayout::new(&[1], true);
        let mut t = Trace::with_layout(&layout, 8);
        for k in 0..8 {
            let tk = k as f64 * 0.5;
            // y - yr = k, x - xh = -k, v = 10 k
            t.push(&[tk, 0.0, k as f64, 1.0, 1.0 + k as f64, 10.0 * k as f64, 0.0]);
        }
        let r = Report::from_trace(&info(), &layout, &t, None);
        // window [2, 4): k = 4..7
        assert_eq!(r.window_s, [2.0, 4.0]);
        let o = &r.outputs[0];
        assert_eq!(o.max_abs_err, Some(7.0));
        let rms = ((16.0 + 25.0 + 36.0 + 49.0) / 4.0f64).sqrt();
        assert!((o.rms_err.unwrap() - rms).abs() < 1e-12);
        assert_eq!(r.observer.as_ref().unwrap()[0].max_abs_err, Some(7.0));
        assert_eq!(r.commands[0].max_abs, Some(70.0));
        assert!(r.bounded);

        let json: serde_json::Value = serde_json::to_value(&r).unwrap();
        assert_eq!(json["schema_version"], SCHEMA_VERSION);
        for key in [
            "schema_version",
            "mode",
            "example",
            "config",
            "method",
            "period_s",
            "duration_s",
            "ticks",
            "window_s",
            "bounded",
            "outputs",
            "observer",
            "commands",
            "aborted",
        ] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
        assert!(json["aborted"].is_null());
        for key in ["latency_ns", "late_commands", "overruns", "rt", "faults"] {
            assert!(json.get(key).is_none(), "{key} must be absent for sim");
        }
        let back: Report = serde_json::from_value(json).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn aborted_before_the_window_gives_nulls() {
        let layout = TraceLayout::new(&[1], false);
        let mut t = Trace::with_layout(&layout, 8);
        t.push(&[0.0, 0.0, 1.0, 0.0, 0.0]);
        let ab = Aborted::new(
            AbortReason::Unbounded("xh11 is not finite (NaN)".into()),
            0.5,
        );
        let r = Report::from_trace(&info(), &layout, &t, Some(ab));
        assert!(!r.bounded);
        assert!(r.observer.is_none());
        let json = serde_json::to_value(&r).unwrap();
        assert!(json["outputs"][0]["max_abs_err"].is_null());
        assert_eq!(json["aborted"]["t_s"], 0.5);
        assert_eq!(json["aborted"]["reason"], "xh11 is not finite (NaN)");
        assert!(json["observer"].is_null());
    }
}
