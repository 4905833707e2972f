//! `fuzzloop run`: the real-time loop as two processes, end to end.
//!
//! 1. **Plan** ([`plan`]): read the config (`--example N` / `--config FILE`, default Example 1),
//!    apply the command line (`--period`, `--duration`, `--loop-name`, `--wait`) to its `[run]`
//!    and `[loop]` tables, and validate the result strictly, as `sim` and `check-config` do: all
//!    sections typed, the controller and the plant built and checked against each other, the
//!    cores present. A bad value is a [`ConfigError`] naming the field (exit 2); nothing has been
//!    started or written.
//! 2. **Effective config**: the validated text goes to `DIR/config.toml` (the original values with
//!    the overrides written in, comments dropped). Both daemons read this one file, so they cannot
//!    disagree with each other or with `run`, and `fuzzloop sim --config DIR/config.toml`
//!    reproduces the run's maths.
//! 3. **Daemons** ([`crate::supervise`]): `controller-daemon` first (it waits for the plant's
//!    descriptor), then `plant-daemon`, each as a direct child process (the binaries next to
//!    `fuzzloop`), with `--config DIR/config.toml --out DIR --period --duration --loop-name`
//!    (`--wait` for the controller; `--lockstep` for both). Progress and the latest p99 values
//!    are shown from their `status` lines; their other output goes to `DIR/plant.log` and
//!    `DIR/controller.log` and, prefixed, to `run`'s stderr.
//! 4. **Merge** ([`crate::merge`]): `trace.csv`, `report.json` (every `run` field of contract.md),
//!    the sim's plots and `latency.png` ([`crate::latency_plot`]).
//!
//! The run has `aborted` set (exit 3) when a daemon died, when `run` was interrupted
//! (SIGINT/SIGTERM: the daemons are stopped cleanly and their files merged), when a daemon
//! stopped early on its own (its reason, prefixed with its role), or when one had to be stopped
//! at the deadline.

use crate::cli::RunArgs;
use crate::error::ToolError;
use crate::latency_plot::{self, LatencyData};
use crate::merge::{self, AbortSource};
use crate::report::{Report, RunInfo};
use crate::sim::{self, ConfigSource, FullConfig, LoadedConfig, SimSettings};
use crate::supervise::{self, Console, DaemonSpec, SuperviseOptions, Supervision};
use crate::trace::{Trace, TraceLayout};
use crate::{builtin, plot};
use fuzzloop_rt::config::{ConfigError, WaitStrategy};
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::out_dir;
use fuzzloop_rt::shutdown::Shutdown;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A validated run, ready to start.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// The effective config (overrides applied), parsed with every section typed.
    pub cfg: LoadedConfig,
    /// Its text, as written to `DIR/config.toml`.
    pub config_text: String,
    /// Period, duration, bound.
    pub settings: SimSettings,
    /// `--lockstep`.
    pub lockstep: bool,
    /// The controller's wait strategy.
    pub wait: WaitStrategy,
    /// The loop name.
    pub loop_name: String,
    /// The run directory.
    pub out: PathBuf,
    /// Draw the PNGs.
    pub plots: bool,
    /// The subsystem orders.
    pub orders: Vec<usize>,
    /// The controller's discretization.
    pub method: String,
    /// The transport the daemons meet over (`--transport`).
    pub transport: fuzzloop_transport::select::TransportKind,
}

impl RunPlan {
    /// `run` or `lockstep` (report.json's `mode`).
    pub fn mode(&self) -> &'static str {
        if self.lockstep { "lockstep" } else { "run" }
    }
}

/// The config `--config`/`--example` chose, and its text.
pub(crate) fn config_text(args: &RunArgs) -> Result<(ConfigSource, String), ConfigError> {
    let source = ConfigSource::choose(args.choice.config.as_deref(), args.choice.example)?;
    let text = source.text()?;
    Ok((source, text))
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

/// The effective config text: `text` with the command line's overrides written into `[run]` and
/// `[loop]`, and a header saying where it came from.
pub fn effective_config(
    text: &str,
    source: &ConfigSource,
    args: &RunArgs,
) -> Result<String, ConfigError> {
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
    let mut applied = Vec::new();
    if let Some(p) = args.period {
        set(&mut doc, "run", "period", format_duration(p).into());
        applied.push(format!("--period {}", format_duration(p)));
    }
    if let Some(d) = args.duration {
        set(&mut doc, "run", "duration", format_duration(d).into());
        applied.push(format!("--duration {}", format_duration(d)));
    }
    if let Some(name) = &args.loop_name {
        fuzzloop_protocol::services::check_loop_name(name)
            .map_err(|e| ConfigError::invalid("--loop-name", e.to_string()))?;
        set(&mut doc, "loop", "name", name.clone().into());
        applied.push(format!("--loop-name {name}"));
    }
    if let Some(w) = args.wait {
        let w = WaitStrategy::from(w).to_string();
        set(&mut doc, "loop", "wait", w.clone().into());
        applied.push(format!("--wait {w}"));
    }
    let body = toml::to_string(&doc).map_err(|e| ConfigError::Parse(e.to_string()))?;
    let overrides = if applied.is_empty() {
        "none".to_string()
    } else {
        applied.join(" ")
    };
    Ok(format!(
        "# The effective config of a `fuzzloop run`: {} with the command line's overrides ({overrides}).\n\
         # Both daemons read this file; `fuzzloop sim --config` on it reproduces the run's maths.\n\n{body}",
        source.label()
    ))
}

/// Reads and validates everything before anything is started (see the module docs).
pub fn plan(args: &RunArgs) -> Result<RunPlan, ToolError> {
    let (source, text) = config_text(args)?;
    // A controller config for the user's own plant has no [plant]: say what to do.
    if let Ok(c) = crate::check::ControllerConfig::from_toml(&text)
        && c.plant.is_none()
    {
        return Err(ConfigError::invalid(
            "plant",
            "the config has no [plant] section, which `fuzzloop run` needs to simulate the plant; \
             to close the loop with your own plant process, use `fuzzloop run --plant external`",
        )
        .into());
    }
    // The file as the user wrote it first, so that its errors are the user's lines.
    let original = FullConfig::from_toml(&text)?;
    // Period and duration checked against each other naming the command line's flags.
    SimSettings::new(&original, args.period, args.duration)?;
    let config_text = effective_config(&text, &source, args)?;
    let file = FullConfig::from_toml(&config_text)?;
    let settings = SimSettings::new(&file, None, None)?;
    let lp = sim::build_loop(&file, settings.period_s())?;
    let cores = fuzzloop_rt::affinity::available_cores();
    for (field, core) in [
        ("loop.plant_core", file.loop_.plant_core),
        ("loop.controller_core", file.loop_.controller_core),
    ] {
        if !cores.is_empty() && !cores.contains(&core) {
            return Err(ConfigError::invalid(
                field,
                format!("core {core} does not exist; the available cores are {cores:?}"),
            )
            .into());
        }
    }
    let out = args.out.clone().unwrap_or_else(|| {
        out_dir::default_out_dir(if args.lockstep { "lockstep" } else { "run" })
    });
    Ok(RunPlan {
        orders: lp.plant.orders().to_vec(),
        method: lp.controller.method().to_string(),
        wait: file.loop_.wait,
        loop_name: file.loop_.name.clone(),
        cfg: LoadedConfig { file, source },
        config_text,
        settings,
        lockstep: args.lockstep,
        out,
        plots: !args.no_plots,
        transport: args.transport.into(),
    })
}

/// The two daemons' command lines (controller first).
pub fn daemon_specs(plan: &RunPlan, bins: &DaemonBins) -> Vec<DaemonSpec> {
    let dir = &plan.out;
    let common = |role| -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![
            "--config".into(),
            dir.join("config.toml").into(),
            "--out".into(),
            dir.clone().into(),
            "--period".into(),
            format_duration(plan.settings.period).into(),
            "--duration".into(),
            format_duration(plan.settings.duration).into(),
            "--loop-name".into(),
            plan.loop_name.clone().into(),
        ];
        if role == "controller" {
            a.push("--wait".into());
            a.push(plan.wait.to_string().into());
        }
        if plan.lockstep {
            a.push("--lockstep".into());
        }
        // Only when it is not the daemons' default, so that the default command lines stay as
        // they were.
        if plan.transport != fuzzloop_transport::select::TransportKind::Iceoryx2 {
            a.push("--transport".into());
            a.push(plan.transport.name().into());
        }
        a
    };
    vec![
        DaemonSpec {
            role: "controller",
            program: bins.controller.clone(),
            args: common("controller"),
        },
        DaemonSpec {
            role: "plant",
            program: bins.plant.clone(),
            args: common("plant"),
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
    std::fs::create_dir_all(dir).map_err(|e| ToolError::io(dir, e))?;
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, &plan.config_text).map_err(|e| ToolError::io(&cfg_path, e))?;
    // Stale daemon files from an earlier run into the same directory would be merged as ours.
    for role in ["plant", "controller"] {
        for ext in ["csv", "json", "hlog"] {
            let _ = std::fs::remove_file(dir.join(format!("{role}.{ext}")));
        }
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
    merge_and_write(plan, sup)
}

/// Reads the daemons' files in `plan.out`, merges them and writes trace.csv, report.json and the
/// plots.
pub fn merge_and_write(plan: &RunPlan, sup: Supervision) -> Result<RunOutcome, ToolError> {
    let dir = &plan.out;
    let plant = merge::read_daemon(dir, "plant");
    let controller = merge::read_daemon(dir, "controller");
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
    let lp = sim::build_loop(&plan.cfg.file, plan.settings.period_s())?;
    let mut reference = |t: f64, yr: &mut [f64]| lp.controller.reference(t, yr);
    let merged = merge::merge(
        &info,
        &plant,
        &controller,
        &sup,
        &mut reference,
        &plan.orders,
    )
    .map_err(|e| ToolError::Daemon(e.to_string()))?;
    let mut report = merged.report;
    report.wall_time_s = Some(sup.wall_s);
    report.loop_name = Some(plan.loop_name.clone());
    report.wait = Some(plan.wait.to_string());
    report.transport = Some(plan.transport.to_string());

    let [trace_path, report_path] =
        crate::report::write_trace_and_report(dir, &merged.trace.trace, &report)?;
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
    Ok(RunOutcome {
        dir: dir.clone(),
        files,
        report,
        abort_source: merged.abort_source,
        supervision: sup,
    })
}

fn write_plots(
    dir: &Path,
    plan: &RunPlan,
    report: &Report,
    layout: &TraceLayout,
    trace: &Trace,
    plant: &merge::DaemonOutput,
    controller: &merge::DaemonOutput,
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
    };
    let mut files = plot::plot_run(dir, layout, trace, &info)?;
    let logs: Vec<_> = [plant, controller]
        .iter()
        .filter_map(|d| d.hlog.as_ref())
        .collect();
    let deadline_ns = (!plan.lockstep).then(|| {
        (plan.cfg.file.loop_.command_deadline * plan.settings.period.as_nanos() as f64).round()
            as u64
    });
    let data = LatencyData::from_logs(&logs, deadline_ns);
    files.push(latency_plot::plot_latency(dir, &data, &title)?);
    Ok(files)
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
        assert!(p.out.starts_with("runs"));
        assert!(p.out.to_string_lossy().contains("run-"));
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
            "--out",
            "/tmp/x",
        ]))
        .unwrap();
        let back = FullConfig::from_toml(&p.config_text).unwrap();
        assert_eq!(back.run.period, Duration::from_micros(500));
        assert_eq!(back.run.duration, Duration::from_secs(3));
        assert_eq!(back.loop_.name, "t-42");
        assert_eq!(back.loop_.wait, WaitStrategy::Blocking);
        assert_eq!(back.name, "example2");
        assert!(p.config_text.starts_with("# The effective config"));
        assert_eq!((p.mode(), p.settings.ticks()), ("lockstep", 6000));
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
        assert_eq!(
            c.join(" "),
            "--config /tmp/x/config.toml --out /tmp/x --period 500us --duration 3s --loop-name t-42 --wait blocking --lockstep"
        );
        let pl: Vec<String> = specs[1]
            .args
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        assert!(!pl.contains(&"--wait".to_string()));
        assert!(pl.contains(&"--lockstep".to_string()));
    }

    #[test]
    fn bad_values_name_their_field() {
        let e = plan(&args(&["--loop-name", "a/b"])).unwrap_err();
        assert!(e.to_string().starts_with("--loop-name"), "{e}");
        let e = plan(&args(&["--period", "1s", "--duration", "10ms"])).unwrap_err();
        assert!(e.to_string().starts_with("--duration"), "{e}");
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
