//! (b) The closed loop: one run of Example 1 per call, exactly as `fuzzloop run` runs it — the
//! same library calls ([`crate::run::plan`], [`crate::run::execute`]): both daemons as child
//! processes of this one, `--transport`, `--wait`, `--period`, `--duration`, a loop name of its
//! own, and the bench's config (Example 1 with `--cores`, `--spin-window` and `--rt` written into
//! `[loop]`), so that every pair runs with the same cores and settings.
//!
//! A run's directory (`loop/<pair>/round-<r>/`, `sweep/<period>/`) keeps what `run` writes
//! (report.json, the daemons' logs, json and `.hlog`s, no plots; the per-tick traces
//! `trace.csv`, `plant.csv`, `controller.csv` only with `--keep-traces`). The bench reads back the
//! report (late commands, ticks, CPU of each daemon, RT settings) and both daemons' interval logs
//! (the phases' full histograms, so that the rounds of a pair merge exactly).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::PHASES;
use fuzzloop_rt::shutdown::Shutdown;

use super::hist::{self, Hist};
use super::{BenchPlan, Binaries, CpuPct, LoopResult, Pair, SweepPoint, relative, wait_arg};
use crate::args::{ConfigChoice, PlantArg, RunArgs, TransportArg};
use crate::error::ToolError;
use crate::runner::supervise::Console;

/// The per-tick traces of a loop run (about 1 MB a second of loop at 1 kHz), removed once the
/// run is read unless `--keep-traces`.
pub const TRACES: [&str; 3] = ["trace.csv", "plant.csv", "controller.csv"];

/// One closed-loop run's figures.
#[derive(Debug, Clone)]
pub struct LoopRun {
    /// Its directory, relative to `--out`.
    pub rel: String,
    /// Each phase's histogram (both daemons' logs merged).
    pub hists: BTreeMap<String, Hist>,
    /// Late commands.
    pub late_commands: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Overruns.
    pub overruns: u64,
    /// CPU seconds and wall seconds of the plant, then of the controller.
    pub cpu_wall: [(f64, f64); 2],
    /// The RT settings granted.
    pub rt: RtReport,
    /// Why it stopped early, if it did.
    pub aborted: Option<String>,
}

impl LoopRun {
    /// This run as a point of the rate sweep.
    pub fn sweep_point(&self, period: Duration) -> SweepPoint {
        let cd = self
            .hists
            .get("control_delay")
            .map(hist::percentiles)
            .unwrap_or_default();
        SweepPoint {
            period_s: period.as_secs_f64(),
            late_commands: self.late_commands,
            ticks: self.ticks,
            control_delay: cd,
            late_pct: if self.ticks > 0 {
                100.0 * self.late_commands as f64 / self.ticks as f64
            } else {
                0.0
            },
            overruns: self.overruns,
            aborted: self.aborted.clone(),
        }
    }
}

/// The runs of one pair, merged.
#[derive(Debug, Clone, Default)]
pub struct PairRuns {
    /// The runs, in order.
    pub runs: Vec<LoopRun>,
}

impl PairRuns {
    /// Adds a run.
    pub fn add(&mut self, run: LoopRun) {
        self.runs.push(run);
    }

    /// Each run's phase histograms, in order (`hist::write_logs`' rounds).
    pub fn rounds(&self) -> hist::Rounds<'_> {
        self.runs.iter().map(|r| &r.hists).collect()
    }

    /// A phase over all runs.
    pub fn hist(&self, phase: &str) -> Hist {
        let mut acc = hist::empty();
        for r in &self.runs {
            if let Some(h) = r.hists.get(phase) {
                hist::add(&mut acc, h);
            }
        }
        acc
    }

    /// bench.json's `loop.<pair>`.
    pub fn result(&self) -> LoopResult {
        let p = |k: &str| hist::percentiles(&self.hist(k));
        let sum = |f: &dyn Fn(&LoopRun) -> u64| self.runs.iter().map(f).sum::<u64>();
        let pct = |i: usize| {
            let (cpu, wall) = self.runs.iter().fold((0.0, 0.0), |(c, w), r| {
                (c + r.cpu_wall[i].0, w + r.cpu_wall[i].1)
            });
            if wall > 0.0 { 100.0 * cpu / wall } else { 0.0 }
        };
        LoopResult {
            wake: p("wake"),
            y_oneway: p("y_oneway"),
            compute: p("compute"),
            v_oneway: p("v_oneway"),
            control_delay: p("control_delay"),
            late_commands: sum(&|r| r.late_commands),
            ticks: sum(&|r| r.ticks),
            cpu_pct: CpuPct {
                plant: pct(0),
                controller: pct(1),
            },
            overruns: sum(&|r| r.overruns),
            runs: self.runs.iter().map(|r| r.rel.clone()).collect(),
            aborted: self
                .runs
                .iter()
                .filter_map(|r| r.aborted.as_ref().map(|a| format!("{}: {a}", r.rel)))
                .collect(),
        }
    }
}

/// Sets `table.key = value` in a TOML document.
fn set(doc: &mut toml::Table, table: &str, key: &str, value: toml::Value) {
    let t = doc
        .entry(table.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = t {
        t.insert(key.to_string(), value);
    }
}

/// Writes `dir/bench-config.toml`: Example 1 with the bench's cores, spin window and RT settings
/// in `[loop]`.
pub fn write_config(plan: &BenchPlan, dir: &Path) -> Result<PathBuf, ToolError> {
    write_config_as(plan, dir, "bench-config.toml", &[], &[])
}

/// Writes `dir/<name>`: [`write_config`]'s config with `edits` then written into `[loop]` and
/// the `[loop]` keys of `remove` removed (the RT matrix's settings).
pub fn write_config_as(
    plan: &BenchPlan,
    dir: &Path,
    name: &str,
    edits: &[(&str, toml::Value)],
    remove: &[&str],
) -> Result<PathBuf, ToolError> {
    let (_, text) = crate::builtin::example(1)
        .ok_or_else(|| ToolError::Usage("the built-in Example 1 is missing".into()))?;
    write_config_text(plan, dir, name, "Example 1", text, edits, remove)
}

/// Writes `dir/<name>`: the config `text` (called `what` in its header) with the bench's `[loop]`
/// settings, then `edits` written into `[loop]` and the keys of `remove` removed.
pub fn write_config_text(
    plan: &BenchPlan,
    dir: &Path,
    name: &str,
    what: &str,
    text: &str,
    edits: &[(&str, toml::Value)],
    remove: &[&str],
) -> Result<PathBuf, ToolError> {
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ToolError::Usage(format!("{what}: {e}")))?;
    set(
        &mut doc,
        "loop",
        "plant_core",
        (plan.cores[0] as i64).into(),
    );
    set(
        &mut doc,
        "loop",
        "controller_core",
        (plan.cores[1] as i64).into(),
    );
    set(
        &mut doc,
        "loop",
        "spin_window",
        format_duration(plan.spin_window).into(),
    );
    if let Some(p) = plan.fifo() {
        set(&mut doc, "loop", "fifo_priority", i64::from(p).into());
    }
    set(&mut doc, "loop", "mlockall", plan.rt.into());
    for (k, v) in edits {
        set(&mut doc, "loop", k, v.clone());
    }
    if let Some(toml::Value::Table(t)) = doc.get_mut("loop") {
        for k in remove {
            t.remove(*k);
        }
    }
    let body = toml::to_string(&doc).map_err(|e| ToolError::Usage(e.to_string()))?;
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!(
            "# fuzzloop bench: {what} with the bench's [loop] settings (cores, spin window, RT).\n\n{body}"
        ),
    )
    .map_err(|e| ToolError::io(&path, e))?;
    Ok(path)
}

/// Runs `pair`'s loop once at `period` into `dir/rel` and reads its figures.
#[allow(clippy::too_many_arguments)]
pub fn run_one(
    plan: &BenchPlan,
    bins: &Binaries,
    config: &Path,
    pair: Pair,
    period: Duration,
    rel: &str,
    dir: &Path,
    stop: &Shutdown,
) -> Result<LoopRun, ToolError> {
    run_one_for(
        plan,
        bins,
        config,
        pair,
        period,
        plan.duration,
        rel,
        dir,
        stop,
    )
}

/// [`run_one`] for `duration` rather than the plan's.
#[allow(clippy::too_many_arguments)]
pub fn run_one_for(
    plan: &BenchPlan,
    bins: &Binaries,
    config: &Path,
    pair: Pair,
    period: Duration,
    duration: Duration,
    rel: &str,
    dir: &Path,
    stop: &Shutdown,
) -> Result<LoopRun, ToolError> {
    let out = dir.join(rel);
    // Short (a Unix socket path has 107 bytes): `b<pid>-uds-spin-r1`, `b<pid>-sweep-500us`.
    let short = rel
        .trim_start_matches("loop/")
        .replace("round-", "r")
        .replace(['/', '.'], "-")
        .replace('+', "_");
    let loop_name = format!("b{}-{short}", std::process::id());
    let args = RunArgs {
        choice: ConfigChoice {
            example: None,
            config: Some(config.to_path_buf()),
        },
        duration: Some(duration),
        period: Some(period),
        out: Some(out.clone()),
        lockstep: false,
        wait: Some(wait_arg(pair.wait)),
        loop_name: Some(loop_name),
        plant: PlantArg::Sim,
        plant_timeout: None,
        transport: Some(TransportArg::from(pair.transport)),
        no_plots: true,
        format: Default::default(),
        no_floor: true,
        inject: None,
        // A run directory of its own, under the bench's --out (checked by the bench).
        force: true,
    };
    let run_plan = crate::run::plan(&args)?;
    // Not a terminal: the live line is printed once, the daemons' lines go to their logs too.
    let console = Console::new(false, Duration::from_secs(3600));
    let outcome = crate::run::execute(&run_plan, &bins.daemons, stop, &console)?;
    let report = &outcome.report;

    let mut hists: BTreeMap<String, Hist> = BTreeMap::new();
    let logs = [
        crate::runner::merge::read_plant(&out).hlog,
        crate::runner::merge::read_controller(&out).hlog,
    ];
    for log in logs.iter().flatten() {
        for i in &log.intervals {
            let tag = i.tag.clone().unwrap_or_default();
            hist::add(hists.entry(tag).or_insert_with(hist::empty), &i.histogram);
        }
    }
    for phase in PHASES {
        hists.entry(phase.to_string()).or_insert_with(hist::empty);
    }
    if !plan.keep_traces {
        for f in TRACES {
            // Read already; one that is missing (a run that ended early) is no error.
            let _ = std::fs::remove_file(out.join(f));
        }
    }
    let cpu_wall = match &report.daemons {
        Some(d) => [
            (d.plant.cpu_s.total(), d.plant.wall_s.unwrap_or(0.0)),
            (
                d.controller.cpu_s.total(),
                d.controller.wall_s.unwrap_or(0.0),
            ),
        ],
        None => [(0.0, 0.0); 2],
    };
    Ok(LoopRun {
        rel: relative(&out, dir),
        hists,
        late_commands: report.late_commands.unwrap_or(0),
        ticks: if report.ticks_run > 0 {
            report.ticks_run
        } else {
            report.ticks
        },
        overruns: report.overruns.unwrap_or(0),
        cpu_wall,
        rt: report.rt.clone().unwrap_or_default(),
        aborted: report.aborted.as_ref().map(|a| a.reason.to_string()),
    })
}
