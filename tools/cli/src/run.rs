//! `fuzzloop run`: the real-time loop as two processes, end to end.
//!
//! 1. **Plan** ([`plan`]): the config is handled once, in the order ripgrep goes from its raw
//!    arguments to its checked ones: the text is read (`--example N` / `--config FILE`, default
//!    Example 1) and parsed into a TOML table; every command-line override (`--period`,
//!    `--duration`, `--loop-name`, `--wait`, `--lockstep`, `--transport`) is written into that
//!    table once ([`EffectiveConfig`]); then the table is parsed and validated once, strictly,
//!    with every section typed, and the controller and the plant are built and checked against
//!    each other, the cores present. A bad value is a [`ConfigError`] naming the field, or the
//!    flag that set it (exit 2); nothing has been started or written.
//! 2. **Effective config**: the table goes to `DIR/config.toml` (the original values with the
//!    overrides written in, comments dropped). It is the daemons' whole configuration: both read
//!    this one file and get nothing else but `--out` and `--loop-name`, so they cannot disagree
//!    with each other or with `run`, and `fuzzloop sim --config DIR/config.toml` reproduces the
//!    run's maths.
//! 3. **Daemons** ([`crate::runner::supervise`]): `controller-daemon` first (it waits for the plant's
//!    descriptor), then `plant-daemon`, each as a direct child process (the binaries next to
//!    `fuzzloop`), with `--config DIR/config.toml --out DIR --loop-name NAME`. Progress and the
//!    latest p99 values are shown from their `status` lines; their other output goes to
//!    `DIR/plant.log` and `DIR/controller.log` and, prefixed, to `run`'s stderr.
//! 4. **Merge** ([`crate::runner::merge`]): `trace.csv` (y_r from the effective config's `[reference]`),
//!    `report.json` (every `run` field of contract.md), the sim's plots and `latency.png`
//!    ([`crate::runner::latency_plot`]).
//!
//! The run has `aborted` set (exit 3) when a daemon died, when `run` was interrupted
//! (SIGINT/SIGTERM: the daemons are stopped cleanly and their files merged), when a daemon
//! stopped early on its own (its reason, as it wrote it), or when one had to be stopped at the
//! deadline.

use crate::args::{RunArgs, TransportArg};
use crate::builtin;
use crate::error::ToolError;
use crate::runner::latency_plot::{self, LatencyData};
use crate::runner::merge::{self, AbortSource};
use crate::runner::plot;
use crate::runner::report::{Report, RunInfo};
use crate::runner::supervise::{self, Console, DaemonSpec, SuperviseOptions, Supervision};
use crate::runner::trace::{Trace, TraceLayout};
use crate::sim::{self, ConfigSource, FullConfig, LoadedConfig, SimSettings};
use fuzzloop_faults::inject::InjectSpec;
use fuzzloop_law::reference::Reference;
use fuzzloop_rt::config::{ConfigError, ConfigFile, WaitStrategy};
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::out_dir;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::iox::Iceoryx2Options;
use fuzzloop_transport::select::TransportKind;
use serde::de::DeserializeOwned;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A validated run, ready to start.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// The effective config (overrides written in), parsed once with every section typed.
    pub cfg: LoadedConfig,
    /// Its text, as written to `DIR/config.toml`.
    pub config_text: String,
    /// Period, duration, bound.
    pub settings: SimSettings,
    /// `--lockstep`, or the config's `run.lockstep`.
    pub lockstep: bool,
    /// The controller's wait strategy.
    pub wait: WaitStrategy,
    /// The loop name.
    pub loop_name: String,
    /// The run directory.
    pub out: PathBuf,
    /// Draw the PNGs.
    pub plots: bool,
    /// `--format`: PNG, or SVG beside PNG.
    pub plot_format: plot::PlotFormat,
    /// The subsystem orders.
    pub orders: Vec<usize>,
    /// The controller's discretization.
    pub method: String,
    /// The transport the daemons meet over (`--transport`, or the config's `loop.transport`).
    pub transport: TransportKind,
    /// y_r of the config's `[reference]`, for the merge.
    pub reference: Reference,
    /// `--inject`: given to both daemons, each injecting its part (empty: nothing).
    pub inject: InjectSpec,
}

impl RunPlan {
    /// `run` or `lockstep` (report.json's `mode`).
    pub fn mode(&self) -> &'static str {
        if self.lockstep { "lockstep" } else { "run" }
    }
}

/// Sets `table.key = value`, creating the table if the file has none.
fn set(doc: &mut toml::Table, table: &str, key: &str, value: toml::Value) {
    let t = doc
        .entry(table.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = t {
        t.insert(key.to_string(), value);
    }
}

/// A config as `run` reads it: the text `--config`/`--example` chose, parsed into a TOML table
/// with every command-line override written in, once (`run`'s raw arguments; [`RunPlan`] is
/// the checked ones). [`parse`](Self::parse) then reads it, once, and names the flag of any
/// override that is wrong; [`text`](Self::text) is `DIR/config.toml`.
#[derive(Debug, Clone)]
pub struct EffectiveConfig {
    /// Where the config came from.
    pub source: ConfigSource,
    /// The config with the overrides written in.
    pub table: toml::Table,
    /// The overrides, as the command line gave them (`--period 500us`), in order.
    pub applied: Vec<String>,
    /// The user's text, to point at its line when the file itself is wrong.
    original: String,
    /// The fields the command line set, and the flag that set each.
    flags: Vec<(&'static str, &'static str)>,
}

impl EffectiveConfig {
    /// Reads the config `args` chose and writes `--period`, `--duration`, `--loop-name`,
    /// `--wait`, `--lockstep` and `--transport` into its `[run]` and `[loop]`.
    pub fn read(args: &RunArgs) -> Result<Self, ConfigError> {
        let source = ConfigSource::choose(args.choice.config.as_deref(), args.choice.example)?;
        let original = source.text()?;
        let table: toml::Table = original
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
        let mut cfg = EffectiveConfig {
            source,
            table,
            applied: Vec::new(),
            original,
            flags: Vec::new(),
        };
        if let Some(p) = args.period {
            cfg.put("run.period", "--period", format_duration(p).into());
        }
        if let Some(d) = args.duration {
            cfg.put("run.duration", "--duration", format_duration(d).into());
        }
        if let Some(name) = &args.loop_name {
            cfg.put("loop.name", "--loop-name", name.clone().into());
        }
        if let Some(w) = args.wait {
            cfg.put(
                "loop.wait",
                "--wait",
                WaitStrategy::from(w).to_string().into(),
            );
        }
        if args.lockstep {
            cfg.put("run.lockstep", "--lockstep", true.into());
        }
        if let Some(t) = args.transport {
            cfg.put(
                "loop.transport",
                "--transport",
                TransportKind::from(t).name().into(),
            );
        }
        Ok(cfg)
    }

    /// Writes `value` into `field` (`run.period`), set by `flag`.
    fn put(&mut self, field: &'static str, flag: &'static str, value: toml::Value) {
        let (table, key) = field.split_once('.').unwrap_or(("", field));
        self.applied.push(match &value {
            toml::Value::Boolean(true) => flag.to_string(),
            toml::Value::String(s) => format!("{flag} {s}"),
            other => format!("{flag} {other}"),
        });
        self.flags.push((field, flag));
        set(&mut self.table, table, key, value);
    }

    /// `DIR/config.toml`: the table, with a header saying where it came from.
    pub fn text(&self) -> Result<String, ConfigError> {
        let body = toml::to_string(&self.table).map_err(|e| ConfigError::Parse(e.to_string()))?;
        let overrides = if self.applied.is_empty() {
            "none".to_string()
        } else {
            self.applied.join(" ")
        };
        Ok(format!(
            "# The effective config of a `fuzzloop run`: {} with the command line's overrides ({overrides}).\n\
             # Both daemons read this file (and get only --out and --loop-name besides); \
             `fuzzloop sim --config` on it reproduces the run's maths.\n\n{body}",
            self.source.label()
        ))
    }

    /// Parses and validates the table, once, with the sections typed `C`, `R`, `P`. An invalid
    /// value the command line set is named by its flag (`--duration: must be at least one
    /// period ...`); a schema error of the file itself points at the user's line.
    pub fn parse<C, R, P>(&self) -> Result<ConfigFile<C, R, P>, ConfigError>
    where
        C: DeserializeOwned,
        R: DeserializeOwned,
        P: DeserializeOwned,
    {
        ConfigFile::from_table(self.table.clone()).map_err(|e| match e {
            // The table has no lines: when the file itself does not fit the schema, its own
            // parser's message names the line (a diagnostic only; the file is not used).
            ConfigError::Parse(_) => match ConfigFile::<C, R, P>::from_toml(&self.original) {
                Err(own @ ConfigError::Parse(_)) => own,
                _ => e,
            },
            other => self.name_the_flag(other),
        })
    }

    /// `e` naming the flag that set its field, when the command line set it (`loop.name` is
    /// `--loop-name`); a duration shorter than a `--period` is `--period`'s.
    pub fn name_the_flag(&self, e: ConfigError) -> ConfigError {
        let ConfigError::Invalid { field, message } = e else {
            return e;
        };
        let by = |f: &str| {
            self.flags
                .iter()
                .find(|(field, _)| *field == f)
                .map(|(_, flag)| *flag)
        };
        let flag = match field.as_str() {
            "run.duration" => by("run.duration").or(by("run.period")),
            f => by(f),
        };
        ConfigError::invalid(flag.map_or(field, str::to_string), message)
    }

    /// A `run.duration` that is not a whole number of periods: warns on stderr with the tick
    /// count, and writes the duration of those ⌈D/T⌉ ticks into the table and `run`, so that the
    /// daemons run the same ticks without warning again.
    pub fn whole_ticks(&mut self, run: &mut fuzzloop_rt::config::RunConfig) {
        if let Some(w) = fuzzloop_rt::duration::tick_warning(run.duration, run.period) {
            eprintln!("fuzzloop: {w}");
            let n = fuzzloop_rt::duration::ticks(run.duration, run.period);
            let ns = u64::try_from(run.period.as_nanos().saturating_mul(u128::from(n)))
                .unwrap_or(u64::MAX);
            run.duration = std::time::Duration::from_nanos(ns);
            set(
                &mut self.table,
                "run",
                "duration",
                format_duration(run.duration).into(),
            );
        }
    }

    /// Whether the file has a `[plant]`.
    pub fn has_plant(&self) -> bool {
        self.table.contains_key("plant")
    }
}

/// Reads and validates everything before anything is started (see the module docs).
pub fn plan(args: &RunArgs) -> Result<RunPlan, ToolError> {
    let mut cfg = EffectiveConfig::read(args)?;
    // A controller config for the user's own plant has no [plant]: say what to do.
    if !cfg.has_plant() {
        return Err(ConfigError::invalid(
            "plant",
            "the config has no [plant] section, which `fuzzloop run` needs to simulate the plant; \
             to close the loop with your own plant process, use `fuzzloop run --plant external`",
        )
        .into());
    }
    let mut file: FullConfig = cfg.parse()?;
    cfg.whole_ticks(&mut file.run);
    let config_text = cfg.text()?;
    let transport =
        fuzzloop_node::node::loop_transport(&file.loop_).map_err(|e| cfg.name_the_flag(e))?;
    let settings = SimSettings::from_run(&file.run);
    // The controller and the plant, built and checked against each other as the daemons will.
    let lp = sim::build_loop(&file, settings.period_s())?;
    let lockstep = file.run.lockstep;
    let inject = args.inject.clone().unwrap_or_default();
    fuzzloop_node::node::virtual_time_only(&file.loop_, &inject, settings.period, lockstep)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| out_dir::default_out_dir(if lockstep { "lockstep" } else { "run" }));
    Ok(RunPlan {
        orders: lp.plant.orders().to_vec(),
        method: lp.controller.method().to_string(),
        reference: lp.controller.params().reference().clone(),
        wait: file.loop_.wait,
        loop_name: file.loop_.name.clone(),
        cfg: LoadedConfig {
            file,
            source: cfg.source,
        },
        config_text,
        settings,
        lockstep,
        out,
        plots: !args.no_plots,
        plot_format: args.format,
        transport,
        inject,
    })
}

/// The arguments every daemon of a `run` gets: its config is all in `DIR/config.toml`.
pub fn daemon_args(dir: &Path, loop_name: &str) -> Vec<OsString> {
    vec![
        "--config".into(),
        dir.join("config.toml").into(),
        "--out".into(),
        dir.into(),
        "--loop-name".into(),
        loop_name.into(),
        // `run` checked the directory itself (`--out`, `--force`): the daemons write into it.
        "--force".into(),
    ]
}

/// The two daemons' command lines (controller first): [`daemon_args`], and `--inject` when
/// faults are injected (the same SPEC to both: each injects its own part).
pub fn daemon_specs(plan: &RunPlan, bins: &DaemonBins) -> Vec<DaemonSpec> {
    let mut args = daemon_args(&plan.out, &plan.loop_name);
    if !plan.inject.is_empty() {
        args.extend(["--inject".into(), plan.inject.text().into()]);
    }
    vec![
        DaemonSpec {
            role: "controller",
            program: bins.controller.clone(),
            args: args.clone(),
        },
        DaemonSpec {
            role: "plant",
            program: bins.plant.clone(),
            args,
        },
    ]
}

/// Where the daemon binaries are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DaemonBins {
    /// `plant-daemon`.
    pub plant: PathBuf,
    /// `controller-daemon`.
    pub controller: PathBuf,
}

impl DaemonBins {
    /// The binaries of this build, next to the running executable.
    pub fn of_this_build() -> Result<Self, ToolError> {
        Ok(DaemonBins {
            plant: supervise::sibling_binary("plant-daemon").map_err(ToolError::Daemon)?,
            controller: supervise::sibling_binary("controller-daemon")
                .map_err(ToolError::Daemon)?,
        })
    }
}

/// A finished (or aborted) run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The run directory.
    pub dir: PathBuf,
    /// The files `run` wrote (not the daemons').
    pub files: Vec<PathBuf>,
    /// The report.
    pub report: Report,
    /// Where `aborted` came from.
    pub abort_source: Option<AbortSource>,
    /// How the daemons ended.
    pub supervision: Supervision,
}

/// Starts the daemons of `plan`, supervises them and merges their outputs (module docs, steps
/// 2–4). `stop` is `run`'s SIGINT/SIGTERM flag.
pub fn execute(
    plan: &RunPlan,
    bins: &DaemonBins,
    stop: &Shutdown,
    console: &Console,
) -> Result<RunOutcome, ToolError> {
    let dir = &plan.out;
    // The room for every file of the run, checked before anything is created, then the
    // merge's share held until the merge writes (fuzzloop_rt::space).
    let (daemons, merge) = files_bytes(plan);
    let merge_bytes: u64 = merge.iter().map(|f| f.1).sum();
    fuzzloop_rt::space::check_free(dir, daemons + merge_bytes)?;
    // And the room for both daemons' flight records in their tmpfs.
    let n = plan.orders.len();
    let states: usize = plan.orders.iter().sum();
    let ticks = plan.settings.ticks();
    let records = fuzzloop_node::flight::record_bytes(
        1 + n + states + 2 * n,
        true,
        fuzzloop_node::plant_end::PLANT_PHASES.len(),
        ticks,
    ) + fuzzloop_node::flight::record_bytes(
        1 + 2 * n + states + n,
        false,
        fuzzloop_node::controller_end::CONTROLLER_PHASES.len(),
        ticks,
    );
    fuzzloop_rt::space::check_free_for(
        &fuzzloop_node::flight::flight_dir(),
        records,
        "the daemons' flight records",
        "point FUZZLOOP_FLIGHT_DIR at a larger tmpfs, or shorten the run",
    )?;
    // And the memory for both recordings: the records and each phase's raw samples.
    let phases = (fuzzloop_node::plant_end::PLANT_PHASES.len()
        + fuzzloop_node::controller_end::CONTROLLER_PHASES.len()) as u64;
    fuzzloop_rt::space::check_memory("the daemons' recordings", records + 16 * phases * ticks)?;
    // And the iceoryx2 domain: this OS user's own, before any daemon starts (issue 14).
    if plan.transport == TransportKind::Iceoryx2 {
        Iceoryx2Options::from_env(&plan.loop_name)
            .config()
            .and_then(|c| fuzzloop_transport::domain::precheck(&c))
            .map_err(|e| ToolError::Daemon(e.to_string()))?;
    }
    let reservation = open_run_dir(dir, &merge, &plan.config_text)?;
    // Stale daemon files from an earlier run into the same directory would be merged as ours.
    for role in ["plant", "controller"] {
        for ext in ["csv", "json", "hlog"] {
            let _ = std::fs::remove_file(dir.join(format!("{role}.{ext}")));
        }
        fuzzloop_node::flight::remove_left(dir, role);
    }
    console.line(&format!(
        "fuzzloop run: {} ({}), T = {}, {} = {} ticks, loop `{}`, {}, wait {}, into {}",
        plan.cfg.source.label(),
        plan.mode(),
        format_duration(plan.settings.period),
        format_duration(plan.settings.duration),
        plan.settings.ticks(),
        plan.loop_name,
        plan.transport,
        plan.wait,
        dir.display()
    ));
    let specs = daemon_specs(plan, bins);
    let sup = supervise::supervise(
        &specs,
        &SuperviseOptions {
            dir: dir.clone(),
            duration: plan.settings.duration,
            lockstep: plan.lockstep,
            kill_after: supervise::kill_after(plan.settings.ticks()),
            startup: supervise::STARTUP_ALLOWANCE,
        },
        stop,
        console,
    )
    .map_err(|e| ToolError::Daemon(e.to_string()))?;
    // The merge writes each file into its reserved room; what is left goes back after.
    let outcome = merge_and_write(plan, sup);
    reservation.release();
    outcome
}

/// Set (to anything) to skip `fuzzloop run`'s stall floor before the run, as `--no-floor` does;
/// the tests set it.
pub const ENV_NO_FLOOR: &str = "FUZZLOOP_NO_FLOOR";

/// How long `fuzzloop run` measures the stall floor before its run.
pub const PRE_RUN_FLOOR: Duration = Duration::from_secs(2);

/// The stall floor `fuzzloop run` measured on its two cores before the run.
#[derive(Debug, Clone)]
pub struct PreRunFloor {
    /// Both loop cores spinning at once.
    pub measured: crate::bench::floor::Measured,
}

impl PreRunFloor {
    /// The one line `run` prints: its late commands per second against the floor's gaps ≥ the
    /// command deadline per second.
    pub fn line(&self, plan: &RunPlan, report: &Report) -> String {
        let lp = &plan.cfg.file.loop_;
        let deadline = Duration::from_secs_f64(plan.settings.period_s() * lp.command_deadline);
        let ticks = if report.ticks_run > 0 {
            report.ticks_run
        } else {
            report.ticks
        };
        let secs = ticks as f64 * plan.settings.period_s();
        let late = report.late_commands.unwrap_or(0);
        let rate = self.measured.per_s_over(deadline);
        let gaps = crate::bench::hist::percentiles(&self.measured.merged());
        format!(
            "floor: {late} late commands in {secs:.1} s ({:.2}/s) against {rate:.2}/s gaps >= {} \
             (the command deadline) of a thread spinning on each of cores {}, measured for {} \
             before the run (longest gap {})",
            if secs > 0.0 { late as f64 / secs } else { 0.0 },
            format_duration(deadline),
            self.measured
                .cores
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(","),
            format_duration(PRE_RUN_FLOOR),
            crate::runner::supervise::short_ns(gaps.max),
        )
    }
}

/// Measures the stall floor on the run's two cores for [`PRE_RUN_FLOOR`] (module
/// [`crate::bench::floor`]), unless `--no-floor`, lockstep or [`ENV_NO_FLOOR`].
pub fn pre_run_floor(
    args: &RunArgs,
    plan: &RunPlan,
    console: &Console,
) -> Result<Option<PreRunFloor>, ToolError> {
    if args.no_floor || plan.lockstep || std::env::var_os(ENV_NO_FLOOR).is_some() {
        return Ok(None);
    }
    let lp = &plan.cfg.file.loop_;
    console.line(&format!(
        "fuzzloop run: measuring the stall floor on cores {},{} for {} (--no-floor skips it) ...",
        lp.plant_core,
        lp.controller_core,
        format_duration(PRE_RUN_FLOOR)
    ));
    let measured =
        crate::bench::floor::measure(&[lp.plant_core, lp.controller_core], PRE_RUN_FLOOR)?;
    Ok(Some(PreRunFloor { measured }))
}

/// Makes the run directory `dir` if need be, holds the room of `files` in it until each is
/// written (fuzzloop_rt::space), and writes `config_text` as `config.toml` into its share. A
/// refusal leaves no directory behind that it made.
pub(crate) fn open_run_dir(
    dir: &Path,
    files: &[(String, u64)],
    config_text: &str,
) -> Result<fuzzloop_rt::space::Reservation, ToolError> {
    let existed = dir.exists();
    std::fs::create_dir_all(dir).map_err(|e| ToolError::io(dir, e))?;
    let reservation = match fuzzloop_rt::space::Reservation::take(dir, files) {
        Ok(r) => r,
        Err(e) => {
            if !existed {
                let _ = std::fs::remove_dir(dir);
            }
            return Err(e.into());
        }
    };
    let cfg_path = dir.join("config.toml");
    fuzzloop_rt::out_dir::write_file(&cfg_path, |w| w.write_all(config_text.as_bytes()))
        .map_err(|e| ToolError::io(&cfg_path, e))?;
    Ok(reservation)
}

/// The bytes the daemons' files can take at most, and the merge's files (config.toml,
/// trace.csv, report.json, the plots), each with the bytes it can take at most, for `plan`.
pub fn files_bytes(plan: &RunPlan) -> (u64, Vec<(String, u64)>) {
    use fuzzloop_rt::space;
    let n = plan.orders.len();
    let states: usize = plan.orders.iter().sum();
    let ticks = plan.settings.ticks();
    let seconds = plan.settings.duration.as_secs_f64();
    // The daemons' CSV columns after `seq` (their `csv_header`s): the plant's t, y, x, v, u and
    // `late`; the controller's t, y_r, y, x̂, v.
    let plant = fuzzloop_node::files::daemon_files_bytes(
        1 + n + states + 2 * n + 1,
        fuzzloop_node::plant_end::PLANT_PHASES.len(),
        ticks,
        seconds,
    );
    let controller = fuzzloop_node::files::daemon_files_bytes(
        1 + 2 * n + states + n,
        fuzzloop_node::controller_end::CONTROLLER_PHASES.len(),
        ticks,
        seconds,
    );
    let mut merge = vec![
        ("config.toml".to_string(), plan.config_text.len() as u64),
        (
            "trace.csv".to_string(),
            space::csv_bytes(ticks, 1 + 2 * n + 2 * states + 2 * n),
        ),
        ("report.json".to_string(), space::JSON_BYTES),
    ];
    if plan.plots {
        // The plots run writes (crate::runner::plot::plot_run with the true state, and latency.png).
        let layout = TraceLayout::new(&plan.orders, true);
        let names = (1..=n)
            .map(|i| format!("y{i}.png"))
            .chain(
                layout
                    .state_suffixes()
                    .into_iter()
                    .map(|s| format!("x{s}.png")),
            )
            .chain(["commands.png".to_string(), "latency.png".to_string()]);
        let svg = plan.plot_format == plot::PlotFormat::Svg;
        for name in names {
            // --format svg: each time plot's SVG beside it (latency.png has none).
            if svg && name != "latency.png" {
                merge.push((name.replace(".png", ".svg"), space::PLOT_BYTES));
            }
            merge.push((name, space::PLOT_BYTES));
        }
    }
    (plant + controller, merge)
}

/// Reads the daemons' files in `plan.out`, merges them and writes trace.csv, report.json and the
/// plots.
pub fn merge_and_write(plan: &RunPlan, sup: Supervision) -> Result<RunOutcome, ToolError> {
    let dir = &plan.out;
    // What killed daemons held for their files is the merge's room now.
    fuzzloop_rt::space::remove_stale(dir);
    let plant = merge::read_plant(dir);
    let controller = merge::read_controller(dir);
    let info = RunInfo {
        mode: plan.mode().into(),
        example: plan.cfg.source.example(),
        config: plan.cfg.source.label(),
        name: plan.cfg.file.name.clone(),
        method: plan.method.clone(),
        period_s: plan.settings.period_s(),
        duration_s: plan.settings.duration.as_secs_f64(),
        ticks: plan.settings.ticks(),
        bound: plan.settings.bound,
    };
    let merged = merge::merge(
        &info,
        &plant,
        &controller,
        &sup,
        &plan.reference,
        &plan.orders,
    )
    .map_err(|e| ToolError::Daemon(e.to_string()))?;
    let mut report = merged.report;
    report.wall_time_s = Some(sup.wall_s);
    report.loop_name = Some(plan.loop_name.clone());
    report.wait = Some(plan.wait.to_string());
    report.transport = Some(plan.transport.to_string());
    if !plan.inject.is_empty() {
        // Each injected item, with what the daemons counted of it, before the faults that
        // happened (contract.md, Additions).
        let injected = [
            plant
                .summary
                .as_ref()
                .and_then(|s| s.fields.injected.clone()),
            controller
                .summary
                .as_ref()
                .and_then(|s| s.fields.injected.clone()),
        ];
        let [p, c] = injected.map(Option::unwrap_or_default);
        let counts = fuzzloop_node::files::Injected {
            spec: plan.inject.text(),
            controller_stalled: c.controller_stalled,
            ..p
        };
        let mut faults = sim::injected_items(&plan.inject, plan.settings.period, &counts);
        faults.extend(report.faults.take().unwrap_or_default());
        report.faults = Some(faults);
    }

    let [trace_path, report_path] =
        crate::runner::report::write_trace_and_report(dir, &merged.trace.trace, &report)?;
    let mut files = vec![dir.join("config.toml"), trace_path, report_path];
    if plan.plots {
        files.extend(write_plots(
            dir,
            plan,
            &report,
            &merged.trace.layout,
            &merged.trace.trace,
            &plant,
            &controller,
        )?);
    }
    // What the killed daemons' flight records held is in trace.csv and report.json now.
    for role in ["plant", "controller"] {
        fuzzloop_node::flight::remove_left(dir, role);
    }
    Ok(RunOutcome {
        dir: dir.clone(),
        files,
        report,
        abort_source: merged.abort_source,
        supervision: sup,
    })
}

/// `fuzzloop merge DIR`: the merge of [`merge_and_write`] over what the daemons left in `dir`,
/// without a supervisor (a run of the daemons by hand, or a `run` whose supervisor died).
///
/// The config is `DIR/config.toml` where `run` wrote one, else the one the daemons name (their
/// summary's or flight record's `config`: a path or a built-in name). The period, the planned
/// ticks, the loop name and the mode are the daemons' own (the plant's first).
pub fn merge_dir(
    dir: &Path,
    no_plots: bool,
    format: plot::PlotFormat,
) -> Result<RunOutcome, ToolError> {
    if !dir.is_dir() {
        return Err(ToolError::io(
            dir,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such directory"),
        ));
    }
    let plant = merge::read_plant(dir);
    let controller = merge::read_controller(dir);
    // The daemons' own settings: summary first, else flight record; the plant's first.
    struct Own {
        config: String,
        period_s: f64,
        mode: fuzzloop_node::files::Mode,
        loop_name: String,
        transport: String,
        ticks: Option<u64>,
    }
    let own = [
        plant.summary.as_ref().map(|s| Own {
            config: s.config.clone(),
            period_s: s.period_s,
            mode: s.mode,
            loop_name: s.loop_name.clone(),
            transport: s.transport.clone(),
            ticks: Some(s.fields.ticks_planned),
        }),
        plant.flight.as_ref().map(|f| Own {
            config: f.config.clone(),
            period_s: f.period_s,
            mode: f.mode,
            loop_name: f.loop_name.clone(),
            transport: f.transport.clone(),
            ticks: Some(f.capacity),
        }),
        controller.summary.as_ref().map(|s| Own {
            config: s.config.clone(),
            period_s: s.period_s,
            mode: s.mode,
            loop_name: s.loop_name.clone(),
            transport: s.transport.clone(),
            ticks: None,
        }),
        controller.flight.as_ref().map(|f| Own {
            config: f.config.clone(),
            period_s: f.period_s,
            mode: f.mode,
            loop_name: f.loop_name.clone(),
            transport: f.transport.clone(),
            ticks: None,
        }),
    ]
    .into_iter()
    .flatten()
    .next()
    .ok_or_else(|| {
        ToolError::Daemon(format!(
            "{} holds no daemon files to merge (plant.json, controller.json, or a flight record \
             *.flight)",
            dir.display()
        ))
    })?;
    let written = dir.join("config.toml");
    let mut args = RunArgs::default();
    if written.exists() {
        args.choice.config = Some(written);
    } else if let Some(n) = own
        .config
        .strip_prefix("example")
        .and_then(|n| n.parse::<u8>().ok())
    {
        args.choice.example = Some(n);
    } else {
        args.choice.config = Some(PathBuf::from(&own.config));
    }
    if own.period_s > 0.0 {
        let period = Duration::from_nanos((own.period_s * 1e9).round() as u64);
        args.period = Some(period);
        if let Some(ticks) = own.ticks.filter(|t| *t > 0) {
            args.duration = Some(period * ticks as u32);
        }
    }
    args.lockstep = own.mode == fuzzloop_node::files::Mode::Lockstep;
    args.loop_name = Some(own.loop_name);
    // The transport they met over (report.json's `transport`); a name this build does not know
    // leaves the config's.
    args.transport = own
        .transport
        .parse::<TransportKind>()
        .ok()
        .map(TransportArg::from);
    args.out = Some(dir.to_path_buf());
    args.no_plots = no_plots;
    args.format = format;
    let mut plan = plan(&args)?;
    plan.out = dir.to_path_buf();
    let wall_s = [
        &plant.summary.as_ref().map(|s| s.wall_s),
        &controller.summary.as_ref().map(|s| s.wall_s),
    ]
    .into_iter()
    .flatten()
    .fold(0.0f64, |a, b| a.max(*b));
    let sup = Supervision {
        ends: Vec::new(),
        first_death: None,
        interrupted: None,
        wall_s,
    };
    // The room for the merge's files, with what killed daemons held given back first: a full
    // disk is said before anything is written, and the records stay for a merge once there is
    // room. (config.toml is there already, or not written.)
    fuzzloop_rt::space::remove_stale(dir);
    let (_, files) = files_bytes(&plan);
    let bytes = files
        .iter()
        .filter(|f| f.0 != "config.toml")
        .map(|f| f.1)
        .sum();
    fuzzloop_rt::space::check_free(dir, bytes)?;
    merge_and_write(&plan, sup)
}

fn write_plots(
    dir: &Path,
    plan: &RunPlan,
    report: &Report,
    layout: &TraceLayout,
    trace: &Trace,
    plant: &merge::PlantOutput,
    controller: &merge::ControllerOutput,
) -> Result<Vec<PathBuf>, ToolError> {
    let title = format!(
        "{} {}, {}, T = {}",
        report.example.as_deref().unwrap_or(&report.name),
        plan.mode(),
        report.method,
        format_duration(Duration::from_secs_f64(report.period_s))
    );
    let info = plot::PlotInfo {
        title: title.clone(),
        first_figure: report.example.as_deref().and_then(builtin::first_figure),
        marks: run_marks(plan, trace.len() as u64, plant),
        format: plan.plot_format,
    };
    let mut files = plot::plot_run(dir, layout, trace, &info)?;
    let logs: Vec<_> = [&plant.hlog, &controller.hlog]
        .into_iter()
        .flatten()
        .collect();
    let deadline_ns = (!plan.lockstep).then(|| {
        (plan.cfg.file.loop_.command_deadline * plan.settings.period.as_nanos() as f64).round()
            as u64
    });
    let data = LatencyData::from_logs(&logs, deadline_ns);
    files.push(latency_plot::plot_latency(dir, &data, &title)?);
    Ok(files)
}

/// What a run's plots mark: the stalls of `--inject`, the plant's safe episodes (plant.json's
/// watchdog trips, from the trip's tick until a valid command answered again, or the end) and
/// the late ticks (plant.csv's `late`).
fn run_marks(plan: &RunPlan, ticks: u64, plant: &merge::PlantOutput) -> plot::PlotMarks {
    let period_s = plan.settings.period_s();
    let mut marks = plot::PlotMarks::from_inject(&plan.inject, period_s);
    if let Some(s) = &plant.summary {
        for trip in &s.watchdog {
            let end = trip.recovered_tick.unwrap_or(ticks).max(trip.tick);
            marks.add_ticks(plot::EpisodeKind::Safe, trip.tick, end, period_s);
        }
    }
    if let Some(csv) = &plant.csv
        && let (Some(late), Some(t)) = (csv.column_index("late"), csv.column_index("t"))
    {
        marks
            .late
            .extend(csv.rows().filter(|r| r[late] != 0.0).map(|r| r[t]));
    }
    marks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn args(a: &[&str]) -> RunArgs {
        let cli = Cli::try_parse_from(["fuzzloop", "run"].iter().chain(a)).unwrap();
        match cli.command {
            Command::Run(r) => r,
            _ => unreachable!(),
        }
    }

    #[test]
    fn defaults_are_example_1_for_20_s_at_1_khz() {
        let p = plan(&args(&[])).unwrap();
        assert_eq!(p.cfg.source, ConfigSource::Builtin("example1"));
        assert_eq!(p.settings.period, Duration::from_millis(1));
        assert_eq!(p.settings.duration, Duration::from_secs(20));
        assert_eq!((p.mode(), p.wait), ("run", WaitStrategy::Predict));
        assert_eq!(p.loop_name, "example1");
        assert_eq!(p.transport, TransportKind::Iceoryx2);
        assert!(p.out.starts_with("runs"));
        assert!(p.out.to_string_lossy().contains("run-"));
        assert!(
            p.config_text.contains("overrides (none)"),
            "{}",
            p.config_text
        );
        // y_r of Example 1's [reference] (y_{1,r} = sin t), without a controller.
        let mut yr = [0.0; 2];
        merge::reference_at(&p.reference, 0.5, &mut yr);
        assert!((yr[0] - 0.5f64.sin()).abs() < 1e-15, "{yr:?}");
    }

    #[test]
    fn overrides_are_written_into_the_effective_config() {
        let p = plan(&args(&[
            "--example",
            "2",
            "--period",
            "0.5ms",
            "--duration",
            "3s",
            "--loop-name",
            "t-42",
            "--wait",
            "blocking",
            "--lockstep",
            "--transport",
            "udp",
            "--out",
            "/tmp/x",
        ]))
        .unwrap();
        let back = FullConfig::from_toml(&p.config_text).unwrap();
        assert_eq!(back.run.period, Duration::from_micros(500));
        assert_eq!(back.run.duration, Duration::from_secs(3));
        assert!(back.run.lockstep);
        assert_eq!(back.loop_.name, "t-42");
        assert_eq!(back.loop_.wait, WaitStrategy::Blocking);
        assert_eq!(back.loop_.transport, "udp");
        assert_eq!(back.name, "example2");
        assert!(p.config_text.starts_with("# The effective config"));
        assert!(
            p.config_text.contains(
                "(--period 500us --duration 3s --loop-name t-42 --wait blocking --lockstep --transport udp)"
            ),
            "{}",
            p.config_text
        );
        assert_eq!((p.mode(), p.settings.ticks()), ("lockstep", 6000));
        assert_eq!(p.transport, TransportKind::Udp);
        let bins = DaemonBins {
            plant: "/b/plant-daemon".into(),
            controller: "/b/controller-daemon".into(),
        };
        let specs = daemon_specs(&p, &bins);
        assert_eq!(specs[0].role, "controller");
        let c: Vec<String> = specs[0]
            .args
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        // Everything else is in the effective config; `run` checked --out itself.
        assert_eq!(
            c.join(" "),
            "--config /tmp/x/config.toml --out /tmp/x --loop-name t-42 --force"
        );
        assert_eq!(specs[1].role, "plant");
        assert_eq!(specs[1].args, specs[0].args);
    }

    #[test]
    fn the_config_file_decides_where_no_flag_does() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-runplan-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        let text = builtin::example(1)
            .unwrap()
            .1
            .replace("[run]", "[run]\nlockstep = true")
            .replace("[loop]", "[loop]\ntransport = \"uds\"");
        std::fs::write(&f, text).unwrap();
        let p = plan(&args(&["--config", f.to_str().unwrap()])).unwrap();
        assert_eq!((p.mode(), p.transport), ("lockstep", TransportKind::Uds));
        assert!(p.out.to_string_lossy().contains("lockstep-"));
        let p = plan(&args(&[
            "--config",
            f.to_str().unwrap(),
            "--transport",
            "udp",
        ]))
        .unwrap();
        assert_eq!(
            p.transport,
            TransportKind::Udp,
            "the flag overrides the file"
        );
        let bad = builtin::example(1)
            .unwrap()
            .1
            .replace("[loop]", "[loop]\ntransport = \"tcp\"");
        std::fs::write(&f, bad).unwrap();
        let e = plan(&args(&["--config", f.to_str().unwrap()])).unwrap_err();
        assert!(e.to_string().starts_with("loop.transport"), "{e}");
        // A schema error of the file points at the user's line.
        let bad = builtin::example(1)
            .unwrap()
            .1
            .replacen("substeps = 1", "substepz = 1", 1);
        std::fs::write(&f, bad).unwrap();
        let e = plan(&args(&["--config", f.to_str().unwrap(), "--period", "2ms"])).unwrap_err();
        let e = e.to_string();
        assert!(e.contains("substepz") && e.contains("line"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_values_name_their_field() {
        let e = plan(&args(&["--loop-name", "a/b"])).unwrap_err();
        assert!(e.to_string().starts_with("--loop-name"), "{e}");
        let e = plan(&args(&["--period", "1s", "--duration", "10ms"])).unwrap_err();
        assert!(e.to_string().starts_with("--duration"), "{e}");
        assert!(e.to_string().contains("(1s), got 10ms"), "{e}");
        let e = plan(&args(&["--period", "30s"])).unwrap_err();
        assert!(e.to_string().starts_with("--period"), "{e}");
        let e = plan(&args(&["--config", "/nonexistent/f.toml"])).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/f.toml"), "{e}");
        let dir = std::env::temp_dir().join(format!("fuzzloop-runplan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("bad.toml");
        let text = builtin::example(1)
            .unwrap()
            .1
            .replace("k = [3.0, 20.0]", "k = [-3.0, 20.0]");
        std::fs::write(&f, text).unwrap();
        let e = plan(&args(&["--config", f.to_str().unwrap()])).unwrap_err();
        assert!(e.to_string().contains("controller.subsystem[0].k"), "{e}");
        let text = builtin::example(1).unwrap().1.replace(
            "name = \"example1\"     #",
            "plant_core = 97\nname = \"example1\" #",
        );
        std::fs::write(&f, text).unwrap();
        let e = plan(&args(&["--config", f.to_str().unwrap()])).unwrap_err();
        assert!(e.to_string().starts_with("loop.plant_core"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
