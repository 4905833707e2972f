//! `fuzzloop sim`: the closed loop in one process, no IPC, at a fixed period.
//!
//! The same two objects the daemons step — the pure [`Controller`] and the [`PlantSim`] — are
//! stepped here in lockstep. Per tick k = 0..N-1, with t_k = k·T:
//!
//! 1. check that every state (plant and controller) is finite and within ±`run.bound`, else abort;
//! 2. y_k = plant output, y_{r}(t_k) = the controller's reference;
//! 3. record t, y_r, y, x and x̂ (x̂ as the controller has it *before* the step, i.e. when it computes
//!    the command);
//! 4. `controller.step(t_k, y_k, &mut v)`: the command to hold over [t_k, t_k + T];
//! 5. `plant.advance(t_k, T, v, &mut u)`: u = DZ(v) held, RK4 over the period; record v and u.
//!
//! With `--inject`, steps 4 and 5 run in virtual time (`virtual_time.rs`): the controller answers
//! through the gap rule, the plant's watchdog holds and goes safe as plant-daemon's does, and the
//! recorded v is the command the plant applied over the tick.
//!
//! The trace is preallocated for all N ticks, so the loop itself allocates nothing.

use crate::args::ConfigChoice;
use crate::runner::plot;
use crate::runner::report::{AbortReason, Aborted, Report, RunInfo};
use crate::runner::trace::{Trace, TraceLayout};
use crate::virtual_time::{Counts, TickKind, VirtualLoop};
use crate::{builtin, error::ToolError};
use fuzzloop_controller::config::{
    ControllerSection, ReferenceSection, build_controller, build_params,
};
use fuzzloop_faults::inject::{InjectSpec, Schedule};
use fuzzloop_law::Controller;
use fuzzloop_models::PlantSim;
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::{ConfigError, ConfigFile, Overrides};

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A whole config file with all three domain sections typed (what `sim` and `check-config` read).
pub type FullConfig = ConfigFile<ControllerSection, ReferenceSection, PlantSection>;

/// Where a config came from (shared with the daemons).
pub use fuzzloop_rt::config::ConfigSource;

/// A parsed config and where it came from.
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// The parsed file.
    pub file: FullConfig,
    /// Where it came from.
    pub source: ConfigSource,
}

/// Parses built-in example `n` (1, 2, 3).
pub fn load_example(n: u8) -> Result<LoadedConfig, ConfigError> {
    load_source(ConfigSource::choose(None, Some(n))?)
}

/// Parses a config file.
pub fn load_path(path: &Path) -> Result<LoadedConfig, ConfigError> {
    load_source(ConfigSource::File(path.to_path_buf()))
}

/// `--example N` or `--config FILE`; with neither, Example 1.
pub fn load(choice: &ConfigChoice) -> Result<LoadedConfig, ConfigError> {
    load_source(ConfigSource::choose(
        choice.config.as_deref(),
        choice.example,
    )?)
}

fn load_source(source: ConfigSource) -> Result<LoadedConfig, ConfigError> {
    Ok(LoadedConfig {
        file: FullConfig::load(&source)?,
        source,
    })
}

/// The controller and the plant of one loop, built from a config and checked to match.
pub struct ClosedLoop {
    /// The controller, set up for the loop's period.
    pub controller: Controller,
    /// The simulated plant at x(0).
    pub plant: PlantSim,
    /// Names of the controller's state entries (`xhat[1,2]`, `theta[1,1][3]`, ...), for messages.
    pub controller_state_names: Vec<String>,
}

/// Builds the controller (for period `period_s`) and the plant of `file`, and checks that the plant's
/// subsystem orders equal the controller's. Errors name the field.
pub fn build_loop(file: &FullConfig, period_s: f64) -> Result<ClosedLoop, ConfigError> {
    let params = build_params(&file.controller, &file.reference)?;
    let plant = build_plant(&file.plant)?;
    let controller = build_controller(&params, period_s)?;
    if controller.orders() != plant.orders() {
        return Err(ConfigError::invalid(
            "plant.model",
            format!(
                "model `{}` has subsystem orders {:?}, but [[controller.subsystem]] has orders {:?}",
                file.plant.model,
                plant.orders(),
                controller.orders()
            ),
        ));
    }
    let controller_state_names = (0..controller.state().len())
        .map(|k| params.state_name(k))
        .collect();
    Ok(ClosedLoop {
        controller,
        plant,
        controller_state_names,
    })
}

/// Period, duration and bound of a run: the config's `[run]`, with command-line overrides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    /// The period T.
    pub period: Duration,
    /// The duration D; N = round(D / T) ticks.
    pub duration: Duration,
    /// Abort when a state leaves ±bound.
    pub bound: f64,
}

impl SimSettings {
    /// The config's `[run]` values, overridden by `period` and `duration` where given.
    pub fn new(
        file: &FullConfig,
        period: Option<Duration>,
        duration: Option<Duration>,
    ) -> Result<Self, ConfigError> {
        let r = Overrides {
            period,
            duration,
            ..Default::default()
        }
        .apply(&file.run, &file.loop_)?;
        let s = SimSettings {
            period: r.period,
            duration: r.duration,
            bound: file.run.bound,
        };
        Ok(s)
    }

    /// The values of a `[run]` already checked (overrides written in, as `fuzzloop run` does).
    pub fn from_run(run: &fuzzloop_rt::config::RunConfig) -> Self {
        SimSettings {
            period: run.period,
            duration: run.duration,
            bound: run.bound,
        }
    }

    /// T in seconds.
    pub fn period_s(&self) -> f64 {
        self.period.as_secs_f64()
    }

    /// The number of ticks N = ⌈D / T⌉.
    pub fn ticks(&self) -> u64 {
        fuzzloop_rt::duration::ticks(self.duration, self.period)
    }

    /// The warning when D is not a whole number of periods (the tick count run), if it is not.
    pub fn tick_warning(&self) -> Option<String> {
        fuzzloop_rt::duration::tick_warning(self.duration, self.period)
    }
}

/// The raw result of [`simulate`].
#[derive(Debug, Clone)]
pub struct SimRun {
    /// The trace layout.
    pub layout: TraceLayout,
    /// One row per tick run.
    pub trace: Trace,
    /// Set when the run stopped early.
    pub aborted: Option<Aborted>,
    /// Wall-clock time of the loop (informative).
    pub wall_time: Duration,
    /// What the plant applied over each tick run.
    pub kinds: Vec<TickKind>,
}

/// Why the states are not acceptable, or `None`. Allocates only when it reports.
fn check_states(lp: &ClosedLoop, bound: f64) -> Option<String> {
    let bad = |v: f64| !v.is_finite() || v.abs() > bound;
    let describe = |what: &str, name: &str, v: f64| {
        if v.is_finite() {
            format!("{what} {name} = {v} is outside ±{bound} (run.bound)")
        } else {
            format!("{what} {name} is not finite ({v})")
        }
    };
    if let Some(k) = lp.plant.state().iter().position(|&v| bad(v)) {
        let names = lp.plant.state_names();
        return Some(describe("plant state", &names[k], lp.plant.state()[k]));
    }
    if let Some(k) = lp.controller.state().iter().position(|&v| bad(v)) {
        let name = lp
            .controller_state_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("state[{k}]"));
        return Some(describe(
            "controller state",
            &name,
            lp.controller.state()[k],
        ));
    }
    None
}

/// Runs the loop for `settings.ticks()` ticks (see the module docs), recording every tick.
pub fn simulate(lp: &mut ClosedLoop, settings: &SimSettings) -> SimRun {
    let n = lp.controller.n();
    let mut vl = VirtualLoop::new(
        n,
        &fuzzloop_rt::config::LoopConfig::default(),
        settings.period_s(),
        Schedule::default(),
    );
    simulate_with(lp, settings, &mut vl)
}

/// [`simulate`] in virtual time with the faults of `vl` injected (`virtual_time.rs`): steps 4
/// and 5 become the virtual loop's tick, and v is the command the plant applied.
pub fn simulate_with(lp: &mut ClosedLoop, settings: &SimSettings, vl: &mut VirtualLoop) -> SimRun {
    let start = Instant::now();
    let n = lp.controller.n();
    let layout = TraceLayout::new(lp.plant.orders(), true);
    let ticks = settings.ticks();
    let period_s = settings.period_s();
    let mut trace = Trace::with_layout(&layout, ticks as usize);
    let (mut y, mut yr, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut row = vec![0.0; layout.width()];
    let n_states = layout.n_states();
    let mut aborted = None;
    let mut kinds = Vec::with_capacity(ticks as usize);
    for k in 0..ticks {
        let t = k as f64 * period_s;
        if let Some(reason) = check_states(lp, settings.bound) {
            aborted = Some(Aborted::new(AbortReason::Unbounded(reason), t));
            break;
        }
        lp.plant.output(&mut y);
        lp.controller.reference(t, &mut yr);
        row[layout.t()] = t;
        for i in 0..n {
            row[layout.yr(i)] = yr[i];
            row[layout.y(i)] = y[i];
        }
        let x0 = layout.x(0).unwrap_or(0);
        row[x0..x0 + n_states].copy_from_slice(lp.plant.state());
        let xh0 = layout.xh(0);
        row[xh0..xh0 + n_states].copy_from_slice(&lp.controller.xhat()[..n_states]);
        match vl.tick(&mut lp.controller, k, t, &y) {
            Ok((kind, _)) => kinds.push(kind),
            Err(e) => {
                aborted = Some(Aborted::new(
                    AbortReason::Unbounded(format!("controller step failed: {e}")),
                    t,
                ));
                break;
            }
        }
        v.copy_from_slice(vl.applied());
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            aborted = Some(Aborted::new(
                AbortReason::Unbounded(format!("command v{} is not finite ({})", i + 1, v[i])),
                t,
            ));
            break;
        }
        lp.plant.advance(t, period_s, &v, &mut u);
        for i in 0..n {
            row[layout.v(i)] = v[i];
            if let Some(c) = layout.u(i) {
                row[c] = u[i];
            }
        }
        trace.push(&row);
    }
    if aborted.is_none()
        && let Some(reason) = check_states(lp, settings.bound)
    {
        aborted = Some(Aborted::new(
            AbortReason::Unbounded(reason),
            ticks as f64 * period_s,
        ));
    }
    SimRun {
        layout,
        trace,
        aborted,
        wall_time: start.elapsed(),
        kinds,
    }
}

/// A finished (or aborted) simulation with its report.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    /// The trace layout.
    pub layout: TraceLayout,
    /// The trace.
    pub trace: Trace,
    /// The report (`report.json`).
    pub report: Report,
    /// What the plots mark: the injected stalls, the safe episodes and the late (held) ticks.
    pub marks: plot::PlotMarks,
}

/// Builds the loop of `cfg`, simulates it with `settings` and computes the report. This is the
/// in-process closed loop that tests call; it writes nothing.
pub fn run(cfg: &LoadedConfig, settings: &SimSettings) -> Result<SimOutcome, ConfigError> {
    run_injected(cfg, settings, &InjectSpec::default())
}

/// [`run`] with the faults of `inject` (`--inject`), in virtual time (`virtual_time.rs`), with
/// the config's `[loop]` watchdog, safe command, deadline and gap rule. report.json's `faults`
/// lists each injected item (`"injected": true`) and the plant's watchdog trips.
pub fn run_injected(
    cfg: &LoadedConfig,
    settings: &SimSettings,
    inject: &InjectSpec,
) -> Result<SimOutcome, ConfigError> {
    let mut lp = build_loop(&cfg.file, settings.period_s())?;
    let method = lp.controller.method().to_string();
    let sched = inject.schedule(settings.period);
    let mut vl = VirtualLoop::new(
        lp.controller.n(),
        &cfg.file.loop_,
        settings.period_s(),
        sched,
    );
    let sim = simulate_with(&mut lp, settings, &mut vl);
    let info = RunInfo {
        mode: "sim".into(),
        example: cfg.source.example(),
        config: cfg.source.label(),
        name: cfg.file.name.clone(),
        method,
        period_s: settings.period_s(),
        duration_s: settings.duration.as_secs_f64(),
        ticks: settings.ticks(),
        bound: settings.bound,
    };
    let mut report = Report::from_trace(&info, &sim.layout, &sim.trace, sim.aborted);
    report.wall_time_s = Some(sim.wall_time.as_secs_f64());
    if !lp.controller.params().actuator().is_empty() {
        for (c, &l) in report
            .commands
            .iter_mut()
            .zip(lp.controller.limited_ticks())
        {
            c.limited_ticks = Some(l);
        }
    }
    if !inject.is_empty() {
        report.faults = Some(injected_faults(
            inject,
            vl.counts(),
            settings,
            &cfg.file.loop_,
        ));
    }
    let mut marks = plot::PlotMarks::from_inject(inject, settings.period_s());
    marks.add_per_tick(
        sim.kinds.len() as u64,
        settings.period_s(),
        |k| sim.kinds[k as usize] == TickKind::Safe,
        |k| sim.kinds[k as usize] == TickKind::Held,
    );
    Ok(SimOutcome {
        layout: sim.layout,
        trace: sim.trace,
        report,
        marks,
    })
}

/// report.json's `faults` of a run in virtual time: one entry per injected item, then the plant's
/// watchdog trips (`controller_lost`) and the gap rule's work, as the daemons would report them.
fn injected_faults(
    inject: &InjectSpec,
    c: &Counts,
    settings: &SimSettings,
    loop_cfg: &fuzzloop_rt::config::LoopConfig,
) -> Vec<fuzzloop_faults::Fault> {
    use fuzzloop_faults::{FaultKind, fault_entry};
    let period = settings.period_s();
    let mut out = injected_items(
        inject,
        settings.period,
        &fuzzloop_node::files::Injected {
            spec: inject.text(),
            plant_stalled: c.plant_stalled,
            controller_stalled: c.controller_stalled,
            dropped_y: c.dropped_y,
            dropped_v: c.dropped_v,
            late_v: c.late_v,
        },
    );
    if c.trips > 0 {
        let first = c.first_trip.unwrap_or(0);
        out.push(fault_entry(
            FaultKind::ControllerLost,
            c.trips,
            first,
            first as f64 * period,
            Some(u64::from(loop_cfg.watchdog_ticks)),
            &format!(
                "virtual time: {} ticks held, {} safe; the controller answered {} gaps (longest {} ticks, {} past loop.max_catchup, {} re-entries aligned)",
                c.held, c.safe, c.gaps, c.max_gap, c.beyond_catchup, c.aligned
            ),
        ));
    }
    out
}

/// One `faults` entry per injected item of `inject` (`"injected": true`), with what it did
/// (`c`: sim's counts, or the daemons'): a stall's ticks and onset, the samples or commands
/// lost, the commands late by their delays. Shared by `sim` and `run`.
pub fn injected_items(
    inject: &InjectSpec,
    period: Duration,
    c: &fuzzloop_node::files::Injected,
) -> Vec<fuzzloop_faults::Fault> {
    use fuzzloop_faults::inject::Item;
    use fuzzloop_faults::{FaultKind, fault_entry};
    let mut out = Vec::new();
    for item in inject.items() {
        let (count, first) = match item {
            Item::StallPlant { .. } | Item::StallController { .. } => item
                .window(period)
                .map_or((0, 0), |w| (w.end - w.start, w.start)),
            Item::DropY(_) => (c.dropped_y, 0),
            Item::DropV(_) => (c.dropped_v, 0),
            Item::Seed(_) => continue,
            _ => (c.late_v, 0),
        };
        let mut f = fault_entry(
            FaultKind::Injected,
            count,
            first,
            first as f64 * period.as_secs_f64(),
            None,
            &item.text(),
        );
        f.injected = true;
        out.push(f);
    }
    out
}

/// Writes `trace.csv`, `report.json` and (with `plots`) the plots in that format into `dir`,
/// creating it. Returns the files written.
pub fn write_outputs(
    dir: &Path,
    outcome: &SimOutcome,
    plots: Option<plot::PlotFormat>,
) -> Result<Vec<PathBuf>, ToolError> {
    std::fs::create_dir_all(dir).map_err(|e| ToolError::io(dir, e))?;
    let mut files =
        crate::runner::report::write_trace_and_report(dir, &outcome.trace, &outcome.report)?
            .to_vec();
    if let Some(format) = plots {
        let r = &outcome.report;
        let info = plot::PlotInfo {
            title: format!(
                "{}, {}, T = {}",
                r.example.as_deref().unwrap_or(&r.name),
                r.method,
                fuzzloop_rt::duration::format_duration(Duration::from_secs_f64(r.period_s))
            ),
            first_figure: r.example.as_deref().and_then(builtin::first_figure),
            marks: outcome.marks.clone(),
            format,
        };
        files.extend(plot::plot_run(dir, &outcome.layout, &outcome.trace, &info)?);
    }
    Ok(files)
}
