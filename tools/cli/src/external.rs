//! `fuzzloop run --plant external`: the controller as `run`'s only child, and the plant the
//! user's own process (a hardware driver, a simulator, `examples/python-plant/plant.py`).
//!
//! 1. **Plan** ([`plan`]): the config is read once as for the simulated plant
//!    ([`crate::run::EffectiveConfig`]: the command line's overrides written into its table, then
//!    parsed once), as the controller side reads it ([`ControllerConfig`]: `[plant]` optional
//!    and ignored); the controller is built and checked. The table is `DIR/config.toml`, the
//!    controller's whole configuration. A bad value exits 2, naming the field or the flag. The
//!    external mode runs over iceoryx2 only (a stranger's plant implements PROTOCOL.md).
//! 2. **Recorder** ([`crate::runner::recorder`]): the `telemetry` subscriber is created before the
//!    controller starts, so whatever true state the plant publishes is recorded from its first
//!    tick. The controller itself never subscribes to it (output feedback).
//! 3. **Controller** ([`crate::runner::supervise`]): `controller-daemon` with `--config DIR/config.toml
//!    --out DIR --loop-name NAME` and `--plant-timeout` (`run --plant-timeout`, default 60 s):
//!    it waits that long for a descriptor and stops with `plant_timeout: ...` (exit 3) when none
//!    comes. `run` says on stderr what it waits for and
//!    how to start the Python example. The deadline follows the controller's progress: the plant
//!    may start late, and may run in lockstep or in real time.
//! 4. **Merge** ([`crate::runner::merge`]): with telemetry that fits the controller's orders, the trace
//!    gets the true state (`x..`, `u..`) from it and y from the controller's rows, and
//!    `telemetry.csv` holds the raw samples. Without, the trace has no `x..`/`u..` columns,
//!    `report.json` has `"observer": null`, and the plots show y, y_r, x̂ and v and leave the
//!    observer error out. `report.json` has `"mode": "external"`. `late_commands` are the ticks
//!    the plant's telemetry flags as held; without telemetry, the controller's estimate: the
//!    commands it published after the plant's command deadline plus the samples it never
//!    answered. `overruns` are the sample numbers the controller never received (the plant
//!    skipped them, or a newer sample superseded them).

use crate::args::RunArgs;
use crate::builtin;
use crate::check::{ControllerConfig, build_controller};
use crate::error::ToolError;
use crate::run::{DaemonBins, EffectiveConfig, RunOutcome};
use crate::runner::latency_plot::{self, LatencyData};
use crate::runner::merge::{self, PlantOutput};
use crate::runner::plot;
use crate::runner::recorder::{Recorder, Recording};
use crate::runner::report::RunInfo;
use crate::runner::supervise::{self, Console, DaemonSpec, SuperviseOptions};
use crate::runner::trace::TraceLayout;
use crate::sim::ConfigSource;
use fuzzloop_law::reference::Reference;
use fuzzloop_rt::config::{ConfigError, WaitStrategy};
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::out_dir;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::iox::{ENV_PREFIX, ENV_ROOT, Iceoryx2Options};
use fuzzloop_transport::select::TransportKind;
use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Duration;

/// A validated external-plant run, ready to start.
#[derive(Debug, Clone)]
pub struct ExternalPlan {
    /// The effective config, as the controller reads it.
    pub file: ControllerConfig,
    /// Where the config came from.
    pub source: ConfigSource,
    /// Its text, as written to `DIR/config.toml`.
    pub config_text: String,
    /// The period T.
    pub period: Duration,
    /// The planned duration D.
    pub duration: Duration,
    /// `--lockstep` or the config's `run.lockstep` (the plant decides; this is what `run`
    /// expects).
    pub lockstep: bool,
    /// The controller's wait strategy.
    pub wait: WaitStrategy,
    /// How long the controller waits for the plant to announce itself.
    pub plant_timeout: Duration,
    /// The run directory.
    pub out: PathBuf,
    /// Draw the PNGs.
    pub plots: bool,
    /// The controller's subsystem orders.
    pub orders: Vec<usize>,
    /// The controller's discretization.
    pub method: String,
    /// y_r of the config's `[reference]`, for the merge.
    pub reference: Reference,
}

impl ExternalPlan {
    /// N = ⌈D / T⌉.
    pub fn ticks(&self) -> u64 {
        fuzzloop_rt::duration::ticks(self.duration, self.period)
    }

    /// The loop name.
    pub fn loop_name(&self) -> &str {
        &self.file.loop_.name
    }
}

/// Reads and validates everything before anything is started.
pub fn plan(args: &RunArgs, plant_timeout: Duration) -> Result<ExternalPlan, ToolError> {
    let mut cfg = EffectiveConfig::read(args)?;
    let mut file: ControllerConfig = cfg.parse()?;
    cfg.whole_ticks(&mut file.run);
    let config_text = cfg.text()?;
    let transport =
        fuzzloop_node::node::loop_transport(&file.loop_).map_err(|e| cfg.name_the_flag(e))?;
    if transport != TransportKind::Iceoryx2 {
        let field = if args.transport.is_some() {
            "--transport"
        } else {
            "loop.transport"
        };
        return Err(ConfigError::invalid(
            field,
            format!(
                "`{transport}`: the external mode (`--plant external`) runs over iceoryx2 only (PROTOCOL.md)"
            ),
        )
        .into());
    }
    let controller = build_controller(&file)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| out_dir::default_out_dir("external"));
    Ok(ExternalPlan {
        orders: controller.orders().to_vec(),
        method: controller.method().to_string(),
        reference: controller.params().reference().clone(),
        period: file.run.period,
        duration: file.run.duration,
        wait: file.loop_.wait,
        lockstep: file.run.lockstep,
        plant_timeout,
        plots: !args.no_plots,
        out,
        source: cfg.source,
        config_text,
        file,
    })
}

/// The controller's command line: [`crate::run::daemon_args`] and `--plant-timeout` (the rest
/// is in `DIR/config.toml`).
pub fn controller_spec(plan: &ExternalPlan, bins: &DaemonBins) -> DaemonSpec {
    let mut args: Vec<OsString> = crate::run::daemon_args(&plan.out, plan.loop_name());
    args.push("--plant-timeout".into());
    args.push(format_duration(plan.plant_timeout).into());
    DaemonSpec {
        role: "controller",
        program: bins.controller.clone(),
        args,
    }
}

/// The environment variable naming the loop for a foreign plant (`plant.py` reads it as its
/// `--loop-name` default); the service names derive from it (PROTOCOL.md §2).
pub const ENV_LOOP_NAME: &str = "FUZZLOOP_LOOP_NAME";

/// `value` as one shell word: as it is when it is plain, else in single quotes.
fn shell_word(value: &str) -> String {
    let plain = !value.is_empty()
        && value
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"_-./:@%+=,".contains(&b));
    if plain {
        value.to_string()
    } else {
        format!("'{}'", value.replace('\'', "'\\''"))
    }
}

/// The exact `export` lines a foreign plant's shell needs to join this loop: the iceoryx2
/// domain in force (this OS user's own unless `FUZZLOOP_IOX_*` say otherwise) and the loop
/// name, from which the service names `fuzzloop/<loop>/…` derive (PROTOCOL.md §2).
pub fn plant_env_lines(loop_name: &str) -> Vec<String> {
    let opts = Iceoryx2Options::from_env(loop_name);
    [
        (ENV_PREFIX, opts.effective_prefix()),
        (ENV_ROOT, opts.effective_root()),
        (ENV_LOOP_NAME, loop_name.to_string()),
    ]
    .iter()
    .map(|(k, v)| format!("export {k}={}", shell_word(v)))
    .collect()
}

/// How to start the Python example on this loop, for the waiting message.
fn hint(plan: &ExternalPlan) -> String {
    let n = plan.orders.len();
    let mut s = format!(
        "fuzzloop run: waiting up to {} for a plant to announce itself on loop `{}` \
         (protocol version {}, {n} outputs, {n} inputs, period_ns {}",
        format_duration(plan.plant_timeout),
        plan.loop_name(),
        fuzzloop_protocol::PROTOCOL_VERSION,
        plan.period.as_nanos()
    );
    let opts = Iceoryx2Options::from_env(plan.loop_name());
    s += &format!(
        "; iceoryx2 prefix {}, root {}",
        opts.effective_prefix(),
        opts.effective_root()
    );
    s += "). Start your plant now (PROTOCOL.md), e.g. `python3 examples/python-plant/plant.py";
    if plan.loop_name() != "example1" {
        s += &format!(" --loop-name {}", plan.loop_name());
    }
    if plan.lockstep {
        s += " --lockstep";
    }
    s += "`";
    s
}

/// Starts the recorder and the controller, supervises the controller, and merges.
pub fn execute(
    plan: &ExternalPlan,
    bins: &DaemonBins,
    stop: &Shutdown,
    console: &Console,
) -> Result<RunOutcome, ToolError> {
    let dir = &plan.out;
    // The room for every file of the run, checked, then each of ours held until it is written
    // (the controller holds its own; fuzzloop_rt::space).
    let (controller, ours) = files_bytes(plan);
    let ours_bytes: u64 = ours.iter().map(|f| f.1).sum();
    fuzzloop_rt::space::check_free(dir, controller + ours_bytes)?;
    let reservation = crate::run::open_run_dir(dir, &ours, &plan.config_text)?;
    for f in [
        "plant.csv",
        "plant.json",
        "plant.hlog",
        "controller.csv",
        "controller.json",
        "controller.hlog",
        "telemetry.csv",
    ] {
        let _ = std::fs::remove_file(dir.join(f));
    }
    fuzzloop_node::flight::remove_left(dir, "controller");
    console.line(&format!(
        "fuzzloop run: {} (external plant{}), T = {}, {} = {} ticks, loop `{}`, wait {}, into {}",
        plan.source.label(),
        if plan.lockstep { ", lockstep" } else { "" },
        format_duration(plan.period),
        format_duration(plan.duration),
        plan.ticks(),
        plan.loop_name(),
        plan.wait,
        dir.display()
    ));
    let recorder = Recorder::start(&Iceoryx2Options::from_env(plan.loop_name()), plan.ticks())
        .map_err(|e| ToolError::Daemon(e.to_string()))?;
    console.line(&hint(plan));
    console.line(&format!(
        "fuzzloop run: a plant joins this loop (services fuzzloop/{}/…) with these lines in its \
         shell (PROTOCOL.md §2):",
        plan.loop_name()
    ));
    for l in plant_env_lines(plan.loop_name()) {
        console.line(&l);
    }
    let sup = supervise::supervise(
        &[controller_spec(plan, bins)],
        &SuperviseOptions {
            dir: dir.clone(),
            duration: plan.duration,
            // The plant's clock is not ours: the deadline follows the controller's progress.
            lockstep: true,
            kill_after: supervise::kill_after(plan.ticks()),
            startup: plan.plant_timeout + Duration::from_secs(5),
        },
        stop,
        console,
    );
    let recording = recorder.stop();
    let sup = sup.map_err(|e| ToolError::Daemon(e.to_string()))?;
    let outcome = merge_and_write(plan, sup, &recording, console);
    reservation.release();
    outcome
}

/// The bytes the controller's files can take at most, and ours (config.toml, telemetry.csv,
/// trace.csv, report.json, the plots), each with the bytes it can take at most, for `plan`. The
/// plant's telemetry is sized as the controller's config says (a plant with other counts is
/// recorded anyway, outside the room); its plots are held under both names, `x<ij>.png` with
/// telemetry and `xh<ij>.png` without.
pub fn files_bytes(plan: &ExternalPlan) -> (u64, Vec<(String, u64)>) {
    use fuzzloop_rt::space;
    let n = plan.orders.len();
    let states: usize = plan.orders.iter().sum();
    let ticks = plan.ticks();
    let controller = fuzzloop_node::files::daemon_files_bytes(
        1 + 2 * n + states + n,
        fuzzloop_node::controller_end::CONTROLLER_PHASES.len(),
        ticks,
        plan.duration.as_secs_f64(),
    );
    let mut ours = vec![
        ("config.toml".to_string(), plan.config_text.len() as u64),
        (
            "telemetry.csv".to_string(),
            space::csv_bytes(ticks, 1 + states + 2 * n + 1),
        ),
        (
            "trace.csv".to_string(),
            space::csv_bytes(ticks, 1 + 2 * n + 2 * states + 2 * n),
        ),
        ("report.json".to_string(), space::JSON_BYTES),
    ];
    if plan.plots {
        let suffixes = TraceLayout::new(&plan.orders, true).state_suffixes();
        let names = (1..=n)
            .map(|i| format!("y{i}.png"))
            .chain(suffixes.iter().map(|s| format!("x{s}.png")))
            .chain(suffixes.iter().map(|s| format!("xh{s}.png")))
            .chain(["commands.png".to_string(), "latency.png".to_string()]);
        ours.extend(names.map(|name| (name, space::PLOT_BYTES)));
    }
    (controller, ours)
}

/// Merges the controller's files and the recording, and writes trace.csv, report.json,
/// telemetry.csv and the plots.
pub fn merge_and_write(
    plan: &ExternalPlan,
    sup: supervise::Supervision,
    recording: &Recording,
    console: &Console,
) -> Result<RunOutcome, ToolError> {
    let dir = &plan.out;
    let controller_out = merge::read_controller(dir);
    // The controller's own counts (0 without its summary).
    let (ctl_late, ctl_overruns) = controller_out
        .summary
        .as_ref()
        .map_or((0, 0), |s| (s.late_commands, s.overruns));
    let mut files = vec![dir.join("config.toml")];
    if !recording.samples.is_empty() {
        let p = dir.join("telemetry.csv");
        recording
            .telemetry_trace()
            .write_csv_file(&p)
            .map_err(|e| ToolError::io(&p, e))?;
        files.push(p);
    }
    let plant_trace = recording.plant_trace(&plan.orders, controller_out.csv.as_ref());
    if plant_trace.is_none() && !recording.samples.is_empty() {
        console.line(&format!(
            "fuzzloop run: the plant's telemetry has {} states and {} inputs, the controller {} and {}: \
             recorded in telemetry.csv, left out of the trace",
            recording.n_states,
            recording.n_inputs,
            plan.orders.iter().sum::<usize>(),
            plan.orders.len()
        ));
    }
    let telemetry = plant_trace.is_some();
    // The plant is not ours: it has no summary file; its trace is the telemetry's.
    let plant_out = PlantOutput {
        csv: plant_trace,
        ..PlantOutput::empty("plant")
    };
    let info = RunInfo {
        mode: "external".into(),
        example: plan.source.example(),
        config: plan.source.label(),
        name: plan.file.name.clone(),
        method: plan.method.clone(),
        period_s: plan.period.as_secs_f64(),
        duration_s: plan.duration.as_secs_f64(),
        ticks: plan.ticks(),
        bound: plan.file.run.bound,
    };
    let merged = merge::merge(
        &info,
        &plant_out,
        &controller_out,
        &sup,
        &plan.reference,
        &plan.orders,
    )
    .map_err(|e| ToolError::Daemon(e.to_string()))?;
    let mut report = merged.report;
    if telemetry {
        // The ticks the plant's telemetry flags as held; the sample numbers the controller never
        // received.
        report.late_commands = Some(recording.held());
        report.overruns = Some(ctl_overruns);
    } else {
        // No telemetry: the controller's own view. A tick whose sample it never answered (its
        // `overruns`, the skipped sequence numbers) has no command either.
        report.late_commands = Some(ctl_late + ctl_overruns);
        report.overruns = Some(ctl_overruns);
    }
    if let Some(d) = report.daemons.as_mut() {
        d.plant.exit = "external: not a child of run".into();
        d.plant.log = String::new();
        d.plant.files = if telemetry {
            vec!["telemetry.csv".into()]
        } else {
            Vec::new()
        };
    }
    // Telemetry the recorder dropped (a flood, repeats, seq >= N): one fault, never a row.
    if let Some(f) = recording.fault() {
        let faults = report.faults.get_or_insert_with(Vec::new);
        faults.push(f);
        // contract.md: one entry per kind, in alphabetical order.
        faults.sort_by_key(|f| f.kind.name());
    }
    report.wall_time_s = Some(sup.wall_s);
    report.loop_name = Some(plan.loop_name().to_string());
    report.wait = Some(plan.wait.to_string());
    // The external mode is iceoryx2 only (a stranger's plant implements PROTOCOL.md).
    report.transport = Some(fuzzloop_transport::select::TransportKind::Iceoryx2.to_string());

    files.extend(crate::runner::report::write_trace_and_report(
        dir,
        &merged.trace.trace,
        &report,
    )?);
    if plan.plots {
        let layout: &TraceLayout = &merged.trace.layout;
        let title = format!(
            "{} external, {}, T = {}",
            report.example.as_deref().unwrap_or(&report.name),
            report.method,
            format_duration(plan.period)
        );
        let info = plot::PlotInfo {
            title: title.clone(),
            first_figure: report.example.as_deref().and_then(builtin::first_figure),
            ..plot::PlotInfo::default()
        };
        files.extend(plot::plot_run(dir, layout, &merged.trace.trace, &info)?);
        let logs: Vec<_> = controller_out.hlog.iter().collect();
        let deadline_ns = (!plan.lockstep).then(|| {
            (plan.file.loop_.command_deadline * plan.period.as_nanos() as f64).round() as u64
        });
        let data = LatencyData::from_logs(&logs, deadline_ns);
        files.push(latency_plot::plot_latency(dir, &data, &title)?);
    }
    // A killed controller's flight record is in the trace and the report now.
    fuzzloop_node::flight::remove_left(dir, "controller");
    fuzzloop_rt::space::remove_stale(dir);
    Ok(RunOutcome {
        dir: dir.clone(),
        files,
        report,
        abort_source: merged.abort_source,
        supervision: sup,
    })
}
