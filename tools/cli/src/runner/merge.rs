//! `fuzzloop run`'s merge: the two daemons' files in the run directory become one `trace.csv` and
//! one `report.json`, in the same shape `sim` writes.
//!
//! Inputs (the file contract with the daemons):
//!
//! | file | written by | what the merge takes |
//! |---|---|---|
//! | `plant.csv` `seq,t,y1..,x11..,v1..,u1..,late,skipped` | plant | t, y, x at t_k; v the command the plant *applied*; u = DZ(v) (docs/files.md) |
//! | `controller.csv` `seq,t,yr1..,y1..,xh11..,v1..` | controller | y_r and x̂ of the sample with the same `seq` |
//! | `plant.hlog`, `controller.hlog` | both | the latency phases, merged per tag |
//! | `plant.json`, `controller.json` | both | late commands, overruns, rt, faults, aborted, CPU |
//!
//! The summaries are read with the daemons' own types ([`fuzzloop_node::files`]: a
//! [`PlantSummary`](fuzzloop_node::files::PlantSummary) and a
//! [`ControllerSummary`](fuzzloop_node::files::ControllerSummary), schema version checked), so
//! that the merge reads exactly what the daemons write: a summary that does not parse is a
//! problem of that daemon's files, not a summary of defaults.
//!
//! **The trace.** One row per `plant.csv` row (tick k, skipped ticks included), in the sim's
//! columns (`t, yr.., y.., x.., xh.., v.., u..`). y_r(t_k) is evaluated for every row from the
//! effective config's `[reference]` (the controller's pure reference type, no controller built).
//! x̂ comes from the controller's row with the same `seq`; where there is none (a tick the plant
//! skipped, or after the controller died) the last x̂ the controller had is held, counted in
//! [`MergedTrace`]. When the plant wrote no `plant.csv` (it died), the trace is the
//! controller's rows, without the `x..` and `u..` columns (there is no true state to show) and
//! with v as the controller computed it.
//!
//! **Missing files** are not an error: a daemon that was killed writes no CSV, log or summary.
//! What it recorded is then in its flight record (`<role>.flight`, a symlink to the live file in
//! the tmpfs, [`fuzzloop_node::flight`]): the merge reads the rows, the latency samples and the
//! counters (late commands, overruns, rejections, watchdog trips) from it, as far as the kill,
//! and lists what was missing in [`DaemonOutput::problems`]. Without a record either, it falls
//! back to the daemons' last status lines for late commands and overruns. A role with a record
//! but no summary and no supervisor's word (a run of the daemons by hand) is a daemon that died.

use crate::runner::report::{
    AbortReason, Aborted, DaemonReport, Daemons, Fault, FaultKind, Latencies, Report, RtReport,
    RunInfo,
};
use crate::runner::supervise::{ChildEnd, ExitKind, Supervision};
use crate::runner::trace::{Trace, TraceLayout};
use fuzzloop_law::reference::Reference;
use fuzzloop_node::files::{
    self, ControllerFields, ControllerLoss, Mode, PlantFields, PlantTrip, Summary,
};
use fuzzloop_node::flight::{self, FlightView};
use fuzzloop_rt::latency::{
    IntervalLog, IntervalLogOptions, merge_percentiles, read_interval_log, read_interval_log_file,
};
use serde::de::DeserializeOwned;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// What one daemon left in the run directory; `F` and `W` are its role's summary fields and
/// watchdog entries ([`PlantOutput`], [`ControllerOutput`]).
#[derive(Debug, Clone)]
pub struct DaemonOutput<F, W> {
    /// `plant` or `controller`.
    pub role: String,
    /// `<role>.json`, if it was there and parsed (its schema version checked).
    pub summary: Option<Summary<F, W>>,
    /// `<role>.csv`, if it was there and parsed.
    pub csv: Option<Trace>,
    /// `<role>.hlog`, if it was there and parsed.
    pub hlog: Option<IntervalLog>,
    /// The files that were read.
    pub files: Vec<String>,
    /// What was missing or could not be read.
    pub problems: Vec<String>,
    /// What the daemon's flight record held, when it left one without its summary (killed).
    pub flight: Option<FlightLeft>,
}

/// What a killed daemon's flight record says beyond its rows and samples.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightLeft {
    /// `plant-daemon` or `controller-daemon`.
    pub daemon: String,
    /// Its process id.
    pub pid: u32,
    /// Rows committed.
    pub rows: u64,
    /// The t of the last committed row.
    pub last_t_s: Option<f64>,
    /// T in seconds.
    pub period_s: f64,
    /// How the loop ran, as the daemon was set up.
    pub mode: Mode,
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// The transport the daemon was set up with.
    pub transport: String,
    /// The rows the record had room for (the planned ticks, for the plant).
    pub capacity: u64,
    /// The plant's run id.
    pub run_id: u64,
    /// Late commands.
    pub late_commands: u64,
    /// Overruns.
    pub overruns: u64,
    /// Watchdog trips, and the first's tick and t.
    pub trips: u64,
    /// The first trip's tick and t.
    pub first_trip: Option<(u64, f64)>,
    /// Rejections by reason.
    pub rejected: BTreeMap<String, u64>,
    /// The first rejection's tick and t.
    pub first_reject: Option<(u64, f64)>,
}

impl FlightLeft {
    fn of(v: &FlightView) -> Self {
        FlightLeft {
            daemon: v.meta.daemon.clone(),
            pid: v.meta.pid,
            rows: v.rows,
            last_t_s: v.last_t(),
            period_s: v.meta.period_s,
            mode: v.meta.mode,
            config: v.meta.config.clone(),
            loop_name: v.meta.loop_name.clone(),
            transport: v.meta.transport.clone(),
            capacity: v.meta.capacity,
            run_id: v.run_id,
            late_commands: v.late_commands,
            overruns: v.overruns,
            trips: v.trips,
            first_trip: v.first_trip,
            rejected: v.rejected.iter().cloned().collect(),
            first_reject: v.first_reject,
        }
    }

    /// The faults the record counted: rejections (`bad_sample`) and watchdog trips (the plant's
    /// `controller_lost`, the controller's `plant_lost`).
    pub fn faults(&self, role: &str) -> Vec<Fault> {
        let mut out = Vec::new();
        let rejected: u64 = self.rejected.values().sum();
        if rejected > 0 {
            let (tick, t) = self.first_reject.unwrap_or((0, 0.0));
            out.push(fuzzloop_faults::fault_entry(
                FaultKind::BadSample,
                rejected,
                tick,
                t,
                None,
                "counted by the flight record of a daemon that left no summary",
            ));
        }
        if self.trips > 0 {
            let (tick, t) = self.first_trip.unwrap_or((0, 0.0));
            let kind = if role == "plant" {
                FaultKind::ControllerLost
            } else {
                FaultKind::PlantLost
            };
            out.push(fuzzloop_faults::fault_entry(
                kind,
                self.trips,
                tick,
                t,
                None,
                "watchdog trips counted by the flight record of a daemon that left no summary",
            ));
        }
        out
    }
}

/// What `plant-daemon` left: `plant.json` is a [`fuzzloop_node::files::PlantSummary`].
pub type PlantOutput = DaemonOutput<PlantFields, PlantTrip>;
/// What `controller-daemon` left: `controller.json` is a
/// [`fuzzloop_node::files::ControllerSummary`].
pub type ControllerOutput = DaemonOutput<ControllerFields, ControllerLoss>;

impl<F, W> DaemonOutput<F, W> {
    /// A daemon that left nothing (killed before its files, or an external plant, which has
    /// none): the merge falls back to what the supervisor saw.
    pub fn empty(role: &str) -> Self {
        DaemonOutput {
            role: role.to_string(),
            summary: None,
            csv: None,
            hlog: None,
            files: Vec::new(),
            problems: Vec::new(),
            flight: None,
        }
    }
}

/// Reads `<role>.json` (typed `F`, `W`), `<role>.csv` and `<role>.hlog` from `dir`.
pub fn read_daemon<F: DeserializeOwned, W: DeserializeOwned>(
    dir: &Path,
    role: &str,
) -> DaemonOutput<F, W> {
    let mut out = DaemonOutput::empty(role);
    match files::read(&dir.join(format!("{role}.json"))) {
        Ok(s) => {
            out.summary = Some(s);
            out.files.push(format!("{role}.json"));
        }
        Err(e) => out.problems.push(e.to_string()),
    }
    // A killed daemon left its flight record (and no summary): read it for what is missing.
    let record = match (&out.summary, flight::left_in(dir, role)) {
        (None, Some(link)) => match FlightView::read(&link) {
            Ok(v) => {
                out.files.push(format!("{role}.flight"));
                out.flight = Some(FlightLeft::of(&v));
                Some(v)
            }
            Err(e) => {
                out.problems.push(e.to_string());
                None
            }
        },
        _ => None,
    };
    let csv = dir.join(format!("{role}.csv"));
    if csv.exists() {
        match Trace::read_csv_file(&csv) {
            Ok(t) => {
                out.csv = Some(t);
                out.files.push(format!("{role}.csv"));
            }
            Err(e) => out.problems.push(e.to_string()),
        }
    } else if let Some(v) = &record {
        let mut text = Vec::new();
        let read = v
            .write_csv(&mut text)
            .map_err(|e| e.to_string())
            .and_then(|()| {
                Trace::read_csv(&text[..], &format!("{role}.flight")).map_err(|e| e.to_string())
            });
        match read {
            Ok(t) => out.csv = Some(t),
            Err(e) => out.problems.push(e),
        }
    } else {
        out.problems.push(format!("{}: missing", csv.display()));
    }
    let hlog = dir.join(format!("{role}.hlog"));
    if hlog.exists() {
        match read_interval_log_file(&hlog) {
            Ok(l) => {
                out.hlog = Some(l);
                out.files.push(format!("{role}.hlog"));
            }
            Err(e) => out.problems.push(format!("{}: {e}", hlog.display())),
        }
    } else if let Some(v) = &record {
        match record_log(v) {
            Ok(l) => out.hlog = Some(l),
            Err(e) => out.problems.push(format!("{role}.flight: {e}")),
        }
    } else {
        out.problems.push(format!("{}: missing", hlog.display()));
    }
    out
}

/// The interval log of a flight record's samples, as the daemon would have written it.
fn record_log(v: &FlightView) -> Result<IntervalLog, fuzzloop_rt::RtError> {
    let set = v.latency()?;
    let mut opts = IntervalLogOptions::new(v.start_ns);
    opts.comments.push(format!(
        "{} (pid {}), from its flight record, config {}, loop {}, run {:#018x}, mode {}",
        v.meta.daemon, v.meta.pid, v.meta.config, v.meta.loop_name, v.run_id, v.meta.mode
    ));
    let mut bytes = Vec::new();
    set.write_interval_log(&mut bytes, &opts)?;
    read_interval_log(&bytes)
}

/// Reads what `plant-daemon` left in `dir`.
pub fn read_plant(dir: &Path) -> PlantOutput {
    read_daemon(dir, "plant")
}

/// Reads what `controller-daemon` left in `dir`.
pub fn read_controller(dir: &Path) -> ControllerOutput {
    read_daemon(dir, "controller")
}

/// y_{i,r}(t) of the config's `[reference]` into `yr` (at most n entries), as the controller
/// evaluates it, from its pure reference type alone.
pub fn reference_at(reference: &Reference, t: f64, yr: &mut [f64]) {
    for (o, r) in yr.iter_mut().zip(&reference.outputs) {
        *o = r.value(t);
    }
}

/// Why the daemons' files cannot be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A CSV lacks a column the merge needs.
    #[error("{file} has no column `{column}`")]
    Column {
        /// `plant.csv` or `controller.csv`.
        file: String,
        /// The column.
        column: String,
    },
}

/// The merged trace.
#[derive(Debug, Clone)]
pub struct MergedTrace {
    /// Its layout (`true_state` false when the plant left no `plant.csv`).
    pub layout: TraceLayout,
    /// One row per tick.
    pub trace: Trace,
    /// Rows without a controller row of the same `seq`: x̂ held from the previous one (NaN
    /// before the first).
    pub rows_without_controller: u64,
}

fn columns(t: &Trace, file: &str, names: &[String]) -> Result<Vec<usize>, MergeError> {
    names
        .iter()
        .map(|n| {
            t.column_index(n).ok_or_else(|| MergeError::Column {
                file: file.to_string(),
                column: n.clone(),
            })
        })
        .collect()
}

fn numbered(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

/// Merges `plant.csv` and `controller.csv` into the sim's trace columns (see the module docs).
/// `orders` are the subsystem orders; `reference` is the config's y_r, evaluated at every row's t.
pub fn merge_trace(
    orders: &[usize],
    plant: Option<&Trace>,
    controller: Option<&Trace>,
    reference: &Reference,
) -> Result<MergedTrace, MergeError> {
    let n = orders.len();
    let layout = TraceLayout::new(orders, plant.is_some());
    let suffixes = layout.state_suffixes();
    let xh_names: Vec<String> = suffixes.iter().map(|s| format!("xh{s}")).collect();
    let ctl = match controller {
        Some(c) => {
            let f = "controller.csv";
            Some((
                c,
                columns(c, f, &["seq".into(), "t".into()])?,
                columns(c, f, &numbered("y", n))?,
                columns(c, f, &xh_names)?,
                columns(c, f, &numbered("v", n))?,
            ))
        }
        None => None,
    };
    let mut row = vec![0.0; layout.width()];
    let mut yr = vec![0.0; n];
    let mut missing = 0u64;
    let Some(p) = plant else {
        // No plant.csv: the controller's rows, without true state.
        let rows = controller.map_or(0, |c| c.len());
        let mut trace = Trace::with_layout(&layout, rows);
        if let Some((c, st, cy, cxh, cv)) = &ctl {
            for r in c.rows() {
                let t = r[st[1]];
                row[layout.t()] = t;
                reference_at(reference, t, &mut yr);
                for i in 0..n {
                    row[layout.yr(i)] = yr[i];
                    row[layout.y(i)] = r[cy[i]];
                    row[layout.v(i)] = r[cv[i]];
                }
                for (k, &c) in cxh.iter().enumerate() {
                    row[layout.xh(k)] = r[c];
                }
                trace.push(&row);
            }
        }
        return Ok(MergedTrace {
            layout,
            trace,
            rows_without_controller: 0,
        });
    };
    let f = "plant.csv";
    let pst = columns(p, f, &["seq".into(), "t".into()])?;
    let py = columns(p, f, &numbered("y", n))?;
    let x_names: Vec<String> = suffixes.iter().map(|s| format!("x{s}")).collect();
    let px = columns(p, f, &x_names)?;
    let pv = columns(p, f, &numbered("v", n))?;
    let pu = columns(p, f, &numbered("u", n))?;
    let by_seq: HashMap<u64, usize> = match &ctl {
        Some((c, st, ..)) => c
            .rows()
            .enumerate()
            .map(|(k, r)| (r[st[0]] as u64, k))
            .collect(),
        None => HashMap::new(),
    };
    let mut xh = vec![f64::NAN; suffixes.len()];
    let mut trace = Trace::with_layout(&layout, p.len());
    for r in p.rows() {
        let seq = r[pst[0]] as u64;
        let t = r[pst[1]];
        row[layout.t()] = t;
        reference_at(reference, t, &mut yr);
        let c_row = ctl
            .as_ref()
            .and_then(|(c, ..)| by_seq.get(&seq).map(|&k| c.row(k)));
        match (c_row, &ctl) {
            (Some(cr), Some((_, _, _, cxh, _))) => {
                for (k, &c) in cxh.iter().enumerate() {
                    xh[k] = cr[c];
                }
            }
            _ => missing += 1,
        }
        for i in 0..n {
            row[layout.yr(i)] = yr[i];
            row[layout.y(i)] = r[py[i]];
            row[layout.v(i)] = r[pv[i]];
            if let Some(c) = layout.u(i) {
                row[c] = r[pu[i]];
            }
        }
        for (k, &c) in px.iter().enumerate() {
            if let Some(col) = layout.x(k) {
                row[col] = r[c];
            }
            row[layout.xh(k)] = xh[k];
        }
        trace.push(&row);
    }
    Ok(MergedTrace {
        layout,
        trace,
        rows_without_controller: missing,
    })
}

/// Sums `faults` of several daemons per kind: counts added, the earliest first tick kept (with its
/// time), the largest `ticks_to_safe`, the details joined. The result is in the order of the
/// kinds' names (`bad_sample`, `controller_lost`, `plant_lost`).
pub fn aggregate_faults<'a>(lists: impl IntoIterator<Item = (&'a str, &'a [Fault])>) -> Vec<Fault> {
    let mut by_kind: BTreeMap<&'static str, Fault> = BTreeMap::new();
    for (who, list) in lists {
        for f in list {
            let detail = if f.detail.is_empty() {
                String::new()
            } else {
                format!("{who}: {}", f.detail)
            };
            match by_kind.get_mut(f.kind.name()) {
                None => {
                    by_kind.insert(
                        f.kind.name(),
                        Fault {
                            detail,
                            ..f.clone()
                        },
                    );
                }
                Some(a) => {
                    a.count += f.count;
                    if f.first_tick < a.first_tick {
                        a.first_tick = f.first_tick;
                        a.first_t_s = f.first_t_s;
                    }
                    a.ticks_to_safe = match (a.ticks_to_safe, f.ticks_to_safe) {
                        (Some(x), Some(y)) => Some(x.max(y)),
                        (x, y) => x.or(y),
                    };
                    if !detail.is_empty() {
                        if !a.detail.is_empty() {
                            a.detail.push_str("; ");
                        }
                        a.detail.push_str(&detail);
                    }
                }
            }
        }
    }
    by_kind.into_values().collect()
}

/// Where the run's `aborted` came from.
#[derive(Debug, Clone, PartialEq)]
pub enum AbortSource {
    /// A daemon died (killed by a signal `run` did not send, or a failure exit).
    Died(String),
    /// `run` got SIGINT/SIGTERM and stopped the daemons.
    Interrupted,
    /// A daemon was still running at the deadline.
    Timeout(String),
    /// A daemon (`plant`, `controller`) stopped early on its own; its reason is the run's.
    Daemon(String),
}

/// The run's `aborted` and its source, or `None` for a run that finished. In order: a death
/// (`daemon_died: ...`), an interruption (`interrupted: ...`), a daemon's own reason as it wrote
/// it (the plant's first), a timeout (`timed_out: ...`).
pub fn run_aborted(
    sup: &Supervision,
    plant: &PlantOutput,
    controller: &ControllerOutput,
    merged: &MergedTrace,
    period_s: f64,
) -> Option<(Aborted, AbortSource)> {
    let end_t = |t: &Trace| {
        let c = t.column_index("t").unwrap_or(0);
        t.rows().last().map_or(0.0, |r| r[c] + period_s)
    };
    let reached = end_t(&merged.trace);
    if let Some(role) = sup.first_death {
        let end = sup.end(role)?;
        let mut reason = match end.exit {
            ExitKind::Signalled(_) => format!("{} {}", end.name, end.exit.describe()),
            ExitKind::Exited(_) => format!("{} ended with {}", end.name, end.exit.describe()),
        };
        if let Some(l) = &end.last_stderr
            && end.exit.code().is_some()
        {
            reason += &format!(" ({l})");
        }
        let t_s = if role == "plant" {
            // The plant's last recorded tick (its flight record), plus a period; else the last
            // sample the controller got, plus a period; else the plant's last status.
            plant
                .flight
                .as_ref()
                .and_then(|f| f.last_t_s)
                .map(|t| t + period_s)
                .or(controller.csv.as_ref().filter(|c| !c.is_empty()).map(end_t))
                .or(end.last_status.as_ref().map(|s| s.t_s))
                .unwrap_or(0.0)
        } else {
            // The first tick of the trailing run of late commands in plant.csv.
            plant
                .csv
                .as_ref()
                .and_then(|p| died_controller_t(p, period_s))
                .or(end.reaped_at_t_s)
                .unwrap_or(0.0)
        };
        return Some((
            Aborted::new(AbortReason::DaemonDied(reason), t_s),
            AbortSource::Died(role.to_string()),
        ));
    }
    // No supervisor saw it (a run of the daemons by hand): a record without a summary is a
    // daemon that stopped before finishing; the plant's first.
    for (role, left) in [
        ("plant", plant.flight.as_ref()),
        ("controller", controller.flight.as_ref()),
    ] {
        if let Some(f) = left
            && sup.end(role).is_none()
        {
            let t_s = f.last_t_s.map_or(0.0, |t| t + f.period_s);
            return Some((
                Aborted::new(
                    AbortReason::DaemonDied(format!(
                        "{} (pid {}) stopped without writing its files (killed?); its flight \
                         record ends after {} rows, at t = {t_s} s",
                        f.daemon, f.pid, f.rows
                    )),
                    t_s,
                ),
                AbortSource::Died(role.to_string()),
            ));
        }
    }
    if let Some(sig) = sup.interrupted {
        return Some((
            Aborted::new(
                AbortReason::Interrupted(format!(
                    "fuzzloop run got {} and stopped both daemons",
                    crate::runner::supervise::signal_name(sig)
                )),
                reached,
            ),
            AbortSource::Interrupted,
        ));
    }
    let own = [
        (
            &plant.role,
            plant.summary.as_ref().and_then(|s| s.aborted.as_ref()),
        ),
        (
            &controller.role,
            controller.summary.as_ref().and_then(|s| s.aborted.as_ref()),
        ),
    ];
    for (role, aborted) in own {
        if let Some(a) = aborted {
            return Some((a.clone(), AbortSource::Daemon(role.clone())));
        }
    }
    if let Some((e, why)) = stuck(sup, plant, controller) {
        let how = if e.killed {
            format!(
                "did not stop after SIGTERM and was killed ({})",
                e.exit.describe()
            )
        } else {
            format!("stopped with SIGTERM ({})", e.exit.describe())
        };
        return Some((
            Aborted::new(
                AbortReason::TimedOut(format!(
                    "{} still running at the planned end plus grace, {how}{why}",
                    e.name
                )),
                reached,
            ),
            AbortSource::Timeout(e.role.to_string()),
        ));
    }
    None
}

/// Of the daemons still running at the deadline, the one that held the run up, and why it is
/// that one. When both were, the first rule that tells them apart decides:
/// 1. the one that did not stop within `kill_after` of SIGTERM (it was stuck in a tick);
/// 2. the one whose peer's watchdog tripped over it and was still waiting for it at the end (the
///    controller's `plant_lost`, the plant's `controller_lost`, not recovered);
/// 3. the plant: it owns the clock, and a plant on time ends the run itself, while a controller
///    can only wait for it (in lockstep too: the plant steps when the command comes).
fn stuck<'a>(
    sup: &'a Supervision,
    plant: &PlantOutput,
    controller: &ControllerOutput,
) -> Option<(&'a ChildEnd, &'static str)> {
    let late: Vec<&ChildEnd> = sup.ends.iter().filter(|e| e.timed_out).collect();
    let by_role = |role: &str| late.iter().copied().find(|e| e.role == role);
    match late.as_slice() {
        [] => return None,
        [one] => return Some((one, "")),
        _ => {}
    }
    let killed: Vec<&ChildEnd> = late.iter().copied().filter(|e| e.killed).collect();
    if let [one] = killed.as_slice() {
        return Some((one, "; the other daemon stopped when asked"));
    }
    let plant_lost = controller
        .summary
        .as_ref()
        .and_then(|s| s.watchdog.last())
        .is_some_and(|t| t.resumed_seq.is_none());
    let controller_lost = plant
        .summary
        .as_ref()
        .and_then(|s| s.watchdog.last())
        .is_some_and(|t| t.recovered_tick.is_none());
    match (plant_lost, controller_lost) {
        (true, false) => by_role("plant").map(|e| {
            (
                e,
                "; the controller was still waiting for its samples (plant_lost, not recovered)",
            )
        }),
        (false, true) => by_role("controller").map(|e| {
            (
                e,
                "; the plant was still waiting for its commands (controller_lost, not recovered)",
            )
        }),
        _ => by_role("plant").or(late.first().copied()).map(|e| {
            (
                e,
                "; both were, and the plant owns the loop's clock (a plant on time ends the run)",
            )
        }),
    }
}

/// The time of the first tick of the trailing run of held ticks in plant.csv (`late` = 1, or
/// `skipped` = 1: an overrun tick has no command either), or the end of the trace if the last
/// row is on time.
fn died_controller_t(plant: &Trace, period_s: f64) -> Option<f64> {
    let late = plant.column_index("late")?;
    let skipped = plant.column_index("skipped");
    let t = plant.column_index("t")?;
    let mut first_late = None;
    for r in plant.rows() {
        if r[late] != 0.0 || skipped.is_some_and(|s| r[s] != 0.0) {
            first_late.get_or_insert(r[t]);
        } else {
            first_late = None;
        }
    }
    first_late.or_else(|| plant.rows().last().map(|r| r[t] + period_s))
}

/// Whether every true state, estimate and command in the trace is finite and within ±`bound`.
pub fn trace_within_bound(m: &MergedTrace, bound: f64) -> bool {
    let l = &m.layout;
    let mut cols: Vec<usize> = (0..l.n_states())
        .flat_map(|k| l.x(k).into_iter().chain(std::iter::once(l.xh(k))))
        .collect();
    cols.extend((0..l.n()).map(|i| l.v(i)));
    m.trace.rows().all(|r| {
        cols.iter().all(|&c| {
            let v = r[c];
            // A held x̂ before the controller's first row is NaN: no estimate, not unbounded.
            v.is_nan() && c >= l.xh(0) && c < l.v(0) || v.is_finite() && v.abs() <= bound
        })
    })
}

/// One daemon's entry in `daemons`: from its summary where it wrote one, else from what the
/// supervisor saw (`wait4`'s CPU, the process lifetime).
fn daemon_report<F, W>(d: &DaemonOutput<F, W>, end: Option<&ChildEnd>) -> DaemonReport {
    let s = d.summary.as_ref();
    let wall_s = s.map(|s| s.wall_s).or(end.map(|e| e.lifetime_s));
    let cpu_s = s
        .map(|s| s.cpu_s)
        .or(end.map(|e| e.cpu))
        .unwrap_or_default();
    // The daemon's own figure: its CPU time over the handshake and the loop, divided by the
    // same span's wall time. The process's whole CPU time (setup included) over that span would
    // be nonsense for a short run (a 5 ms run read 224 %). A daemon that left no summary
    // (killed) gets its whole CPU time over its whole lifetime, as `wait4` saw it.
    let cpu_pct = s.map(|s| s.cpu_pct).or(end
        .filter(|e| e.lifetime_s > 0.0)
        .map(|e| 100.0 * e.cpu.total() / e.lifetime_s));
    DaemonReport {
        exit: end.map_or("not started".into(), |e| e.exit.describe()),
        exit_code: end.and_then(|e| e.exit.code()),
        pid: end.map(|e| e.pid),
        cpu_s,
        cpu_pct,
        wall_s,
        ticks: d
            .csv
            .as_ref()
            .map_or(s.map_or(0, |s| s.ticks), |c| c.len() as u64),
        rejected: s
            .map(|s| s.rejected.clone())
            .or(d.flight.as_ref().map(|f| f.rejected.clone()))
            .unwrap_or_default(),
        aborted: s.and_then(|s| s.aborted.clone()),
        files: d.files.clone(),
        log: format!("{}.log", d.role),
    }
}

/// The daemon's `rt`, its lines labelled with its role.
fn rt_of<F, W>(d: &DaemonOutput<F, W>) -> Option<RtReport> {
    d.summary.as_ref().map(|s| s.rt.clone().labelled(&d.role))
}

/// The daemon's `faults`: its summary's, else what its flight record counted, else none.
fn faults_of<F, W>(d: &DaemonOutput<F, W>) -> Vec<Fault> {
    match (&d.summary, &d.flight) {
        (Some(s), _) => s.faults.clone(),
        (None, Some(f)) => f.faults(&d.role),
        (None, None) => Vec::new(),
    }
}

/// Fills the run fields of `report` (built by [`Report::from_trace`] with the run's `aborted`)
/// from the daemons' outputs and the supervision.
pub fn fill_run_fields(
    report: &mut Report,
    plant: &PlantOutput,
    controller: &ControllerOutput,
    sup: &Supervision,
) {
    // Latency: the two interval logs merged per phase; a phase missing from both logs falls back
    // to the daemons' own summaries.
    let logs: Vec<IntervalLog> = [&plant.hlog, &controller.hlog]
        .into_iter()
        .flatten()
        .cloned()
        .collect();
    let mut by_phase = merge_percentiles(&logs).unwrap_or_default();
    let own = [
        plant.summary.as_ref().map(|s| &s.latency_ns),
        controller.summary.as_ref().map(|s| &s.latency_ns),
    ];
    for latency in own.into_iter().flatten() {
        for (k, p) in latency {
            if let Some(p) = p {
                by_phase.entry(k.clone()).or_insert(*p);
            }
        }
    }
    report.latency_ns = Some(Latencies::from_map(&by_phase));

    let plant_status = sup.end("plant").and_then(|e| e.last_status.as_ref());
    let (late, overruns) = match (&plant.summary, &plant.flight) {
        (Some(s), _) => (s.late_commands, s.overruns),
        (None, Some(f)) => (f.late_commands, f.overruns),
        (None, None) => plant_status.map_or((0, 0), |s| (s.late_commands, s.overruns)),
    };
    report.late_commands = Some(late);
    report.overruns = Some(overruns);
    // The controller's clipped ticks per input, when it has actuator limits.
    if let Some(limited) = controller
        .summary
        .as_ref()
        .and_then(|s| s.fields.limited_ticks.as_ref())
    {
        for (c, &l) in report.commands.iter_mut().zip(limited) {
            c.limited_ticks = Some(l);
        }
    }

    report.rt = Some(match (rt_of(plant), rt_of(controller)) {
        (Some(p), Some(c)) => p.merge(&c),
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => RtReport::default(),
    });

    let mut faults = aggregate_faults([
        ("plant", faults_of(plant).as_slice()),
        ("controller", faults_of(controller).as_slice()),
    ]);
    // Deaths the supervisor saw, and (by hand) records left without a summary.
    let mut died: Vec<(String, &str)> = sup
        .ends
        .iter()
        .filter(|e| e.died())
        .map(|e| {
            (
                format!("{} (pid {}) {}", e.name, e.pid, e.exit.describe()),
                e.role,
            )
        })
        .collect();
    for (role, left) in [
        ("plant", plant.flight.as_ref()),
        ("controller", controller.flight.as_ref()),
    ] {
        if let Some(f) = left
            && sup.end(role).is_none()
        {
            died.push((
                format!(
                    "{} (pid {}) left its flight record and no files",
                    f.daemon, f.pid
                ),
                role,
            ));
        }
    }
    if let Some((_, first)) = died.first() {
        let t_s = report.aborted.as_ref().map_or(0.0, |a| a.t_s);
        faults.push(fuzzloop_faults::fault_entry(
            FaultKind::DaemonDied,
            died.len() as u64,
            (t_s / report.period_s).round() as u64,
            t_s,
            None,
            &died
                .iter()
                .map(|(d, _)| d.clone())
                .chain(std::iter::once(format!("first: {first}")))
                .collect::<Vec<_>>()
                .join("; "),
        ));
    }
    report.faults = Some(faults);
    report.daemons = Some(Daemons {
        plant: daemon_report(plant, sup.end("plant")),
        controller: daemon_report(controller, sup.end("controller")),
    });
}

/// The whole merge: trace, report with every run field, and the source of `aborted`.
pub struct Merged {
    /// The trace.
    pub trace: MergedTrace,
    /// The report.
    pub report: Report,
    /// Where `aborted` came from.
    pub abort_source: Option<AbortSource>,
}

/// Merges the daemons' outputs (already read) into the trace and the report; `reference` is the
/// effective config's y_r.
pub fn merge(
    info: &RunInfo,
    plant: &PlantOutput,
    controller: &ControllerOutput,
    sup: &Supervision,
    reference: &Reference,
    orders: &[usize],
) -> Result<Merged, MergeError> {
    let trace = merge_trace(
        orders,
        plant.csv.as_ref(),
        controller.csv.as_ref(),
        reference,
    )?;
    let aborted = run_aborted(sup, plant, controller, &trace, info.period_s);
    let (aborted, source) = match aborted {
        Some((a, s)) => (Some(a), Some(s)),
        None => (None, None),
    };
    // A daemon's own state or step stopped the run (not a peer, the protocol or the supervisor).
    let state_abort = aborted.as_ref().is_some_and(|a| !a.reason.is_peer());
    let mut report = Report::from_trace(info, &trace.layout, &trace.trace, aborted);
    report.bounded = !state_abort && trace_within_bound(&trace, info.bound);
    fill_run_fields(&mut report, plant, controller, sup);
    Ok(Merged {
        trace,
        report,
        abort_source: source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::report::CpuTimes;
    use crate::runner::supervise::StatusLine;
    use fuzzloop_law::reference::{RefSignal, Sine};
    use fuzzloop_node::files::{ControllerSummary, Mode, PlantSummary, SCHEMA_VERSION};
    use fuzzloop_rt::latency::Percentiles;

    /// y_r(t) = 1 + 2 sin(3 t).
    fn reference() -> Reference {
        Reference {
            outputs: vec![RefSignal {
                offset: 1.0,
                sines: vec![Sine {
                    amplitude: 2.0,
                    omega: 3.0,
                    phase: 0.0,
                }],
            }],
        }
    }

    fn yr(t: f64) -> f64 {
        1.0 + 2.0 * (3.0 * t).sin()
    }

    /// A summary as a daemon writes it, with nothing in it but `fields`.
    fn summary<F, W>(role: &str, fields: F) -> Summary<F, W> {
        Summary {
            schema_version: SCHEMA_VERSION,
            role: role.into(),
            run_id: 7,
            mode: Mode::Run,
            ticks: 4,
            period_s: 0.001,
            late_commands: 0,
            overruns: 0,
            rejected: BTreeMap::new(),
            latency_ns: BTreeMap::new(),
            rt: RtReport::default(),
            cpu_s: CpuTimes::default(),
            wall_s: 0.0,
            cpu_pct: 0.0,
            faults: Vec::new(),
            watchdog: Vec::new(),
            aborted: None,
            config: "example1".into(),
            loop_name: "l".into(),
            transport: "iceoryx2".into(),
            wait: "predict".into(),
            rows_dropped: 0,
            recording_bytes_per_tick: 100,
            stopped_by: None,
            loop_page_faults: None,
            fields,
        }
    }

    fn plant_summary() -> PlantSummary {
        summary(
            "plant",
            PlantFields {
                ticks_planned: 4,
                stale_commands: 0,
                controller_ids: vec![9],
                plant: "example1".into(),
                late_tolerance_ns: 5000,
                applied_late: 0,
                injected: None,
            },
        )
    }

    fn controller_summary() -> ControllerSummary {
        summary(
            "controller",
            ControllerFields {
                run_ids: vec![7],
                controller_id: 9,
                superseded: 0,
                method: "semi-implicit".into(),
                plant: Some("example1".into()),
                gaps: Default::default(),
                limited_ticks: None,
                injected: None,
            },
        )
    }

    fn fault(
        kind: FaultKind,
        count: u64,
        first_tick: u64,
        tts: Option<u64>,
        detail: &str,
    ) -> Fault {
        fuzzloop_faults::fault_entry(
            kind,
            count,
            first_tick,
            first_tick as f64 * 1e-3,
            tts,
            detail,
        )
    }

    fn csv(text: &str) -> Trace {
        Trace::read_csv(text.as_bytes(), "mem").unwrap()
    }

    fn plant_csv() -> Trace {
        csv("seq,t,y1,x11,x12,v1,u1,late\n\
             0,0,0.5,0.5,0,1,0.5,0\n\
             1,0.001,0.6,0.6,0.1,2,1.5,0\n\
             2,0.002,0.7,0.7,0.2,2,1.5,1\n\
             3,0.003,0.8,0.8,0.3,3,2.5,0\n")
    }

    fn controller_csv() -> Trace {
        // seq 2 is missing (the plant skipped it); seq 1's command was what the plant held.
        csv("seq,t,yr1,y1,xh11,xh12,v1\n\
             0,0,0,0.5,0,0,1\n\
             1,0.001,0.01,0.6,0.4,0.05,2\n\
             3,0.003,0.03,0.8,0.7,0.25,3\n")
    }

    fn end(role: &'static str, exit: ExitKind) -> ChildEnd {
        ChildEnd {
            role,
            name: format!("{role}-daemon"),
            pid: 42,
            exit,
            cpu: CpuTimes {
                user: 0.5,
                system: 0.1,
            },
            lifetime_s: 2.0,
            signalled_by_us: None,
            timed_out: false,
            killed: false,
            last_status: Some(StatusLine {
                tick: 3,
                t_s: 0.003,
                p99_ns: BTreeMap::new(),
                late_commands: 7,
                overruns: 1,
            }),
            last_stderr: None,
            reaped_at_t_s: Some(0.003),
        }
    }

    fn sup(plant: ExitKind, controller: ExitKind) -> Supervision {
        let ends = vec![end("controller", controller), end("plant", plant)];
        let first_death = ends.iter().find(|e| e.died()).map(|e| e.role);
        Supervision {
            ends,
            first_death,
            interrupted: None,
            wall_s: 2.0,
        }
    }

    #[test]
    fn the_trace_takes_each_value_from_its_owner() {
        let m = merge_trace(
            &[2],
            Some(&plant_csv()),
            Some(&controller_csv()),
            &reference(),
        )
        .unwrap();
        assert_eq!(
            m.trace.columns(),
            ["t", "yr1", "y1", "x11", "x12", "xh11", "xh12", "v1", "u1"]
        );
        assert_eq!(m.trace.len(), 4);
        assert_eq!(
            m.trace.row(1),
            [0.001, yr(0.001), 0.6, 0.6, 0.1, 0.4, 0.05, 2.0, 1.5]
        );
        // seq 2: x̂ held from seq 1, v and u as the plant applied them; y_r, as on every row,
        // from the reference.
        assert_eq!(
            m.trace.row(2),
            [0.002, yr(0.002), 0.7, 0.7, 0.2, 0.4, 0.05, 2.0, 1.5]
        );
        assert_eq!(m.rows_without_controller, 1);
        assert!(trace_within_bound(&m, 1e6));
        assert!(!trace_within_bound(&m, 0.5));
    }

    #[test]
    fn without_plant_csv_the_trace_has_no_true_state() {
        let m = merge_trace(&[2], None, Some(&controller_csv()), &reference()).unwrap();
        assert_eq!(m.trace.columns(), ["t", "yr1", "y1", "xh11", "xh12", "v1"]);
        assert_eq!(m.trace.row(2), [0.003, yr(0.003), 0.8, 0.7, 0.25, 3.0]);
        let m = merge_trace(&[2], None, None, &reference()).unwrap();
        assert!(m.trace.is_empty());
        let err = merge_trace(&[3], Some(&plant_csv()), None, &reference()).unwrap_err();
        assert_eq!(err.to_string(), "plant.csv has no column `x13`");
    }

    #[test]
    fn faults_aggregate_per_kind() {
        let p = vec![fault(FaultKind::BadSample, 2, 10, None, "a")];
        let c = vec![
            fault(FaultKind::BadSample, 3, 5, Some(4), "b"),
            fault(FaultKind::PlantLost, 1, 7, Some(2), ""),
        ];
        let f = aggregate_faults([("plant", p.as_slice()), ("controller", c.as_slice())]);
        assert_eq!(f.len(), 2);
        assert_eq!(
            (f[0].kind, f[0].count, f[0].first_tick, f[0].ticks_to_safe),
            (FaultKind::BadSample, 5, 5, Some(4))
        );
        assert_eq!(f[0].first_t_s, 0.005);
        assert_eq!(f[0].detail, "plant: a; controller: b");
        assert_eq!(f[1].kind, FaultKind::PlantLost);
        // In the order of the names, as report.json always listed them.
        let f = aggregate_faults([(
            "controller",
            &[
                fault(FaultKind::PlantLost, 1, 7, None, ""),
                fault(FaultKind::ControllerLost, 1, 7, None, ""),
            ][..],
        )]);
        assert_eq!(
            (f[0].kind, f[1].kind),
            (FaultKind::ControllerLost, FaultKind::PlantLost)
        );
    }

    fn info() -> RunInfo {
        RunInfo {
            mode: "run".into(),
            example: Some("example1".into()),
            config: "example1".into(),
            name: "example1".into(),
            method: "semi-implicit".into(),
            period_s: 0.001,
            duration_s: 0.004,
            ticks: 4,
            bound: 1e6,
        }
    }

    /// A phase's percentiles, every one `v` ns, over `count` values.
    fn phase(v: u64, count: u64) -> Option<Percentiles> {
        Some(Percentiles {
            p50: v,
            p90: v,
            p99: v,
            p999: v,
            p9999: v,
            max: v,
            count,
        })
    }

    /// The phases each daemon times (the summaries' `latency_ns`, no `.hlog` beside them).
    fn latencies(phases: &[&str]) -> BTreeMap<String, Option<Percentiles>> {
        phases
            .iter()
            .map(|k| (k.to_string(), phase(1000, 4)))
            .collect()
    }

    fn outputs(plant_files: bool) -> (PlantOutput, ControllerOutput) {
        let p = PlantOutput {
            summary: plant_files.then(|| PlantSummary {
                latency_ns: latencies(&["v_oneway", "control_delay"]),
                late_commands: 1,
                overruns: 0,
                rt: RtReport {
                    cores: vec![0],
                    refused: vec!["SCHED_FIFO 80 refused".into()],
                    ..Default::default()
                },
                ..plant_summary()
            }),
            csv: plant_files.then(plant_csv),
            ..DaemonOutput::empty("plant")
        };
        let c = ControllerOutput {
            summary: Some(ControllerSummary {
                latency_ns: latencies(&["wake", "y_oneway", "compute"]),
                rt: RtReport {
                    cores: vec![1],
                    ..Default::default()
                },
                cpu_s: CpuTimes {
                    user: 1.0,
                    system: 0.2,
                },
                wall_s: 2.0,
                cpu_pct: 7.5,
                ..controller_summary()
            }),
            csv: Some(controller_csv()),
            ..DaemonOutput::empty("controller")
        };
        (p, c)
    }

    #[test]
    fn the_summaries_are_read_with_the_daemons_types() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-merge-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = serde_json::to_string_pretty(&plant_summary()).unwrap();
        std::fs::write(dir.join("plant.json"), &text).unwrap();
        let p = read_plant(&dir);
        assert_eq!(p.summary.as_ref(), Some(&plant_summary()));
        assert_eq!(p.files, ["plant.json"]);
        // Another schema version is a problem of the files, not a summary of defaults.
        std::fs::write(
            dir.join("controller.json"),
            text.replace("\"schema_version\": 1", "\"schema_version\": 2"),
        )
        .unwrap();
        let c = read_controller(&dir);
        assert!(c.summary.is_none());
        assert!(
            c.problems[0].contains("schema_version 2"),
            "{:?}",
            c.problems
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_clean_run_has_every_run_field_and_no_abort() {
        let (p, c) = outputs(true);
        let s = sup(ExitKind::Exited(0), ExitKind::Exited(0));
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        let r = &m.report;
        assert!(r.aborted.is_none() && r.bounded && m.abort_source.is_none());
        assert_eq!((r.late_commands, r.overruns), (Some(1), Some(0)));
        let rt = r.rt.as_ref().unwrap();
        assert_eq!(rt.cores, [0, 1]);
        assert_eq!(rt.refused, ["plant: SCHED_FIFO 80 refused"]);
        assert_eq!(r.faults.as_deref(), Some(&[][..]));
        let d = r.daemons.as_ref().unwrap();
        assert_eq!(
            d.controller.cpu_pct,
            Some(7.5),
            "the daemon's own figure (over its handshake and loop), not its whole CPU time (1.2 s) \
             over that span (2 s)"
        );
        assert_eq!(d.plant.exit, "exit status 0");
        let json = serde_json::to_value(r).unwrap();
        for k in ["wake", "y_oneway", "compute", "v_oneway", "control_delay"] {
            assert_eq!(json["latency_ns"][k]["p9999"], 1000, "{k}");
        }
    }

    #[test]
    fn a_phase_neither_daemon_timed_is_null_not_zero() {
        // Over zenoh the daemons do not time the one-way phases (two clocks): `null` in their
        // summaries, and in the report, where a zero would read as "no latency".
        let (mut p, mut c) = outputs(true);
        let none = |m: &mut BTreeMap<String, Option<Percentiles>>, k: &str| {
            m.insert(k.into(), None);
        };
        none(&mut p.summary.as_mut().unwrap().latency_ns, "v_oneway");
        none(&mut c.summary.as_mut().unwrap().latency_ns, "y_oneway");
        let s = sup(ExitKind::Exited(0), ExitKind::Exited(0));
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        let json = serde_json::to_value(&m.report).unwrap();
        let lat = &json["latency_ns"];
        assert!(
            lat["y_oneway"].is_null() && lat["v_oneway"].is_null(),
            "{lat}"
        );
        assert_eq!(lat["control_delay"]["count"], 4, "{lat}");
    }

    #[test]
    fn a_killed_plant_aborts_the_run_with_its_reason() {
        let (p, c) = outputs(false);
        let s = sup(ExitKind::Signalled(libc::SIGKILL), ExitKind::Exited(3));
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        let a = m.report.aborted.as_ref().unwrap();
        assert_eq!(
            a.reason,
            AbortReason::DaemonDied("plant-daemon killed by signal 9 (SIGKILL)".into())
        );
        assert_eq!(
            a.reason.to_string(),
            "daemon_died: plant-daemon killed by signal 9 (SIGKILL)"
        );
        assert!(
            (a.t_s - 0.004).abs() < 1e-12,
            "after the last sample: {}",
            a.t_s
        );
        assert!(m.report.bounded, "a death is not an unbounded state");
        // The plant's CPU comes from wait4 when it left no summary: 0.6 s over 2 s.
        let d = m.report.daemons.as_ref().unwrap();
        assert!((d.plant.cpu_pct.unwrap() - 30.0).abs() < 1e-9);
        assert_eq!(m.abort_source, Some(AbortSource::Died("plant".into())));
        // late commands from the plant's last status line
        assert_eq!(m.report.late_commands, Some(7));
        let f = m.report.faults.as_ref().unwrap();
        assert_eq!((f[0].kind, f[0].count), (FaultKind::DaemonDied, 1));
        assert!(!m.trace.layout.true_state, "no plant.csv, no x columns");
    }

    #[test]
    fn a_dead_controller_is_dated_by_the_plants_late_commands() {
        let p = csv(
            "seq,t,y1,x11,v1,u1,late\n0,0,0,0,0,0,0\n1,0.001,0,0,0,0,0\n2,0.002,0,0,0,0,1\n3,0.003,0,0,0,0,1\n",
        );
        assert_eq!(died_controller_t(&p, 0.001), Some(0.002));
        let p = csv("seq,t,y1,x11,v1,u1,late\n0,0,0,0,0,0,1\n1,0.001,0,0,0,0,0\n");
        assert_eq!(died_controller_t(&p, 0.001), Some(0.002));
    }

    /// Both daemons still running at the deadline: the reason names the one that held the run
    /// up, not the first in start order.
    #[test]
    fn a_timeout_names_the_daemon_that_was_stuck() {
        let timed_out = |killed_plant: bool, killed_controller: bool| {
            let mut s = sup(
                ExitKind::Signalled(if killed_plant {
                    libc::SIGKILL
                } else {
                    libc::SIGTERM
                }),
                ExitKind::Signalled(if killed_controller {
                    libc::SIGKILL
                } else {
                    libc::SIGTERM
                }),
            );
            for e in &mut s.ends {
                e.signalled_by_us = Some(libc::SIGTERM);
                e.timed_out = true;
                e.killed = (e.role == "plant" && killed_plant)
                    || (e.role == "controller" && killed_controller);
            }
            s.first_death = None;
            s
        };
        let reason = |p: &PlantOutput, c: &ControllerOutput, s: &Supervision| {
            let m = merge(&info(), p, c, s, &reference(), &[2]).unwrap();
            let a = m.report.aborted.unwrap();
            assert_eq!(a.reason.kind(), "timed_out", "{}", a.reason);
            a.reason.detail().to_string()
        };
        let (p, c) = outputs(true);
        // 1. The one that did not answer SIGTERM, whichever started first.
        let r = reason(&p, &c, &timed_out(true, false));
        assert!(r.starts_with("plant-daemon still running"), "{r}");
        assert!(r.contains("was killed"), "{r}");
        let r = reason(&p, &c, &timed_out(false, true));
        assert!(r.starts_with("controller-daemon still running"), "{r}");
        // 2. Both stopped when asked: the one its peer's watchdog was still waiting for.
        let loss = |resumed: Option<u64>| ControllerLoss {
            tick: 10,
            t_s: 0.01,
            last_seq: 0,
            peer: "alive".into(),
            peer_detail: "alive, only slow or stalled".into(),
            resumed_seq: resumed,
            picked_up_run_id: None,
        };
        let mut c_waiting = c.clone();
        c_waiting.summary.as_mut().unwrap().watchdog = vec![loss(Some(20)), loss(None)];
        let r = reason(&p, &c_waiting, &timed_out(false, false));
        assert!(r.starts_with("plant-daemon still running"), "{r}");
        assert!(r.contains("plant_lost"), "{r}");
        let mut p_waiting = p.clone();
        p_waiting.summary.as_mut().unwrap().watchdog = vec![PlantTrip {
            tick: 10,
            t_s: 0.01,
            last_valid_tick: Some(0),
            ticks_to_safe: 10,
            peer: "alive".into(),
            peer_detail: "alive, only slow or stalled".into(),
            recovered_tick: None,
        }];
        let r = reason(&p_waiting, &c, &timed_out(false, false));
        assert!(r.starts_with("controller-daemon still running"), "{r}");
        assert!(r.contains("controller_lost"), "{r}");
        // 3. Nothing tells them apart: the plant, the clock's owner.
        let r = reason(&p, &c, &timed_out(false, false));
        assert!(r.starts_with("plant-daemon still running"), "{r}");
    }

    #[test]
    fn a_daemons_own_state_abort_is_not_bounded_but_a_peer_abort_is() {
        let (mut p, c) = outputs(true);
        let s = sup(ExitKind::Exited(3), ExitKind::Exited(3));
        let own = Aborted::new(
            AbortReason::Unbounded("plant state x12 is not finite (NaN)".into()),
            0.003,
        );
        p.summary.as_mut().unwrap().aborted = Some(own.clone());
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        assert_eq!(
            m.report.aborted.as_ref(),
            Some(&own),
            "the daemon's own, as it wrote it"
        );
        assert_eq!(m.abort_source, Some(AbortSource::Daemon("plant".into())));
        assert_eq!(m.report.daemons.as_ref().unwrap().plant.aborted, Some(own));
        assert!(!m.report.bounded);
        p.summary.as_mut().unwrap().aborted = Some(Aborted::new(
            AbortReason::ProtocolMismatch("period 1ms != 2ms".into()),
            0.0,
        ));
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        assert!(m.report.bounded);
        let json = serde_json::to_value(&m.report).unwrap();
        assert_eq!(
            json["aborted"]["reason"],
            "protocol_mismatch: period 1ms != 2ms"
        );
    }

    #[test]
    fn the_supervisors_own_reasons_are_typed() {
        let (p, c) = outputs(true);
        let mut s = sup(ExitKind::Exited(0), ExitKind::Exited(0));
        s.interrupted = Some(libc::SIGINT);
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        let a = m.report.aborted.as_ref().unwrap();
        assert_eq!(
            a.reason.to_string(),
            "interrupted: fuzzloop run got SIGINT and stopped both daemons"
        );
        assert!(m.report.bounded, "an interrupt is not an unbounded state");
        let mut s = sup(ExitKind::Exited(0), ExitKind::Signalled(libc::SIGTERM));
        s.ends[0].signalled_by_us = Some(libc::SIGTERM);
        s.ends[0].timed_out = true;
        s.first_death = None;
        let m = merge(&info(), &p, &c, &s, &reference(), &[2]).unwrap();
        let a = m.report.aborted.as_ref().unwrap();
        assert_eq!(a.reason.kind(), "timed_out");
        assert!(
            a.reason
                .detail()
                .starts_with("controller-daemon still running"),
            "{}",
            a.reason
        );
    }
}
