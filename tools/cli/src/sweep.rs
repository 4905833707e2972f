//! `fuzzloop sweep`: the closed loop over a grid of injected faults, in sim (virtual time), and
//! what each fault does to tracking and to the command (contract.md, Additions).
//!
//! Every point is one `sim --inject` run of the config; the baseline is the same run with nothing
//! injected. Per point, `sweep.json` has the tail figures (as report.json), `peak_abs` of each v
//! over [t_fault, t_fault + 0.5 s] (the whole run for faults without a time), and two ratios
//! against the baseline: `peak_window` (its peak over the same window) and `peak_envelope` (its
//! peak over [1 s, D], the command's normal envelope). A stall point's window starts where the
//! stall ends (the resume tick), since that is where the command can spike.
//!
//! Grids:
//! - `stall`: `stall-plant` gaps of 5, 10, 20, 50, 100 and 200 ticks at onsets 2, 4, 6 and 8 s,
//!   each under `loop.reentry = "align"` and `"none"` (issue 20's table);
//! - `dropout`: `drop-y` and `drop-v` of 1 to 90 %, seeded, under both late policies (with no
//!   delay every delivered command is on time, so the two give the same figures);
//! - `delay`: a fixed command delay `delay-v` and a jitter `jitter-v` (uniform in [0, D]) of 0.1
//!   to 20 periods, each under `loop.late_policy = "discard"` and `"apply-next"`, and the fixed
//!   delay under `apply-next` with `loop.delay_feed = "applied"` too (in virtual time only the
//!   sum of a command's delays matters, so `delay-y` would give the same figures as `delay-v`);
//! - `all`: all three.
//!
//! Each axis's degradation point is the first size at which the worst output's tail RMS exceeds
//! 1.1× the baseline's, or the worst command's peak |v| exceeds 1.5× the baseline's over the
//! same window, or the run leaves its bound; the plots mark it, and the command deadline
//! (`loop.command_deadline`·T, where the discard policy's cliff is) on the delay plot.
//!
//! The points are independent and run on every core, in a fixed order of jobs, so that two
//! sweeps write the same `sweep.json` apart from `wall_time_s`.
//!
//! `--real` adds the real loop ([`real_points`]): one mid-size point per axis of `--grid` that
//! is bounded in sim (`stall-plant` of 50 ticks at half the run; `drop-y`, `drop-v` of 10 %;
//! `delay-v`, `jitter-v` of two periods under `apply-next`), and the undisturbed loop, each run
//! `--repeats` times (3) over the daemons as `fuzzloop run --inject` runs them, and once in sim.
//! `sweep.json`'s `real` and `sweep.md`'s last table give, per point, the worst output's tail
//! RMS in sim and in each repeat, their ratio, and the spread of the repeats.

use crate::args::ConfigChoice;
use crate::error::ToolError;
use crate::runner::report::Report;
use crate::runner::trace::TraceLayout;
use crate::sim::{self, LoadedConfig, SimOutcome, SimSettings};
use clap::{Args, ValueEnum};
use fuzzloop_faults::inject::{InjectSpec, Item};
use fuzzloop_rt::config::{DelayFeed, LatePolicy, ReentryRule};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// `fuzzloop sweep`.
#[derive(Debug, Clone, Args, Default)]
pub struct SweepArgs {
    /// The config.
    #[command(flatten)]
    pub choice: ConfigChoice,
    /// Which fault axes to sweep.
    #[arg(long, value_enum, default_value_t = Grid::All)]
    pub grid: Grid,
    /// Also over the real loop (the daemons): one point per axis, `--repeats` times each.
    #[arg(long)]
    pub real: bool,
    /// With --real: how many times each real point runs.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub repeats: u32,
    /// Where to write; default runs/sweep-<UTC timestamp>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into a non-empty --out: the files fuzzloop writes there (docs/files.md) are removed
    /// first, anything else is left. Without it a non-empty --out is refused (exit 2).
    #[arg(long)]
    pub force: bool,
    /// Do not draw the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// How long each point runs, with a unit; default: the config's run.duration.
    #[arg(long, value_parser = fuzzloop_rt::duration::parse_duration)]
    pub duration: Option<Duration>,
}

/// `--grid`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum Grid {
    /// Plant stalls of 5 to 200 ticks at several onsets, re-entry align and none.
    Stall,
    /// Random loss of samples and commands.
    Dropout,
    /// Fixed delay and jitter of the commands, under both late policies.
    Delay,
    /// All of them.
    #[default]
    All,
}

/// One output's tail figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct OutputPoint {
    /// `y1`, ...
    pub name: String,
    /// Tail max |e|.
    pub max_abs_err: f64,
    /// Tail RMS e.
    pub rms_err: f64,
}

/// One command's figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CommandPoint {
    /// `v1`, ...
    pub name: String,
    /// Tail max |v|.
    pub max_abs: f64,
    /// max |v| over [t_fault, t_fault + 0.5 s] (a stall: from its end), or the whole run.
    pub peak_abs: f64,
    /// `peak_abs` over the baseline's peak in the same window.
    pub peak_window: f64,
    /// `peak_abs` over the baseline's peak over [1 s, D].
    pub peak_envelope: f64,
}

/// One point of the sweep.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Point {
    /// The injected item (`stall-plant@4s+30ms`); empty for the baseline.
    pub fault: String,
    /// Its size in SI units (s, or a probability).
    pub size: f64,
    /// The size in ticks, for stalls.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ticks: Option<u64>,
    /// `loop.reentry` of the run.
    pub reentry: String,
    /// `loop.late_policy` of the run.
    pub late_policy: String,
    /// `loop.delay_feed` of the run.
    pub delay_feed: String,
    /// The plant's watchdog trips (entries into its safe state).
    pub safe_trips: u64,
    /// Per output.
    pub outputs: Vec<OutputPoint>,
    /// Per command.
    pub commands: Vec<CommandPoint>,
    /// The run stayed bounded.
    pub bounded: bool,
}

/// `sweep.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SweepFile {
    /// The file's schema.
    pub schema_version: u32,
    /// The example (or config name).
    pub example: String,
    /// The run with nothing injected.
    pub baseline: Point,
    /// `loop.command_deadline`·T, s: a command whose delays reach it misses its tick.
    pub command_deadline_s: f64,
    /// The points.
    pub points: Vec<Point>,
    /// Wall time of the sweep, s (informative; not compared between runs).
    pub wall_time_s: f64,
    /// `--real`: the points over the daemons.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub real: Option<RealSection>,
}

/// `sweep.json`'s `real`: the points over the daemons beside sim's.
#[derive(Debug, Clone, Serialize)]
pub struct RealSection {
    /// Runs per point.
    pub repeats: u32,
    /// Each run's length, s.
    pub duration_s: f64,
    /// The machine's load average (1, 5, 15 min) before and after the real runs.
    pub load_before: [f64; 3],
    /// After.
    pub load_after: [f64; 3],
    /// The undisturbed loop, then one point per axis.
    pub points: Vec<RealPoint>,
}

/// One point over the daemons, `repeats` times, and in sim.
#[derive(Debug, Clone, Serialize)]
pub struct RealPoint {
    /// The injected item; empty for the undisturbed loop.
    pub fault: String,
    /// `loop.late_policy` of the runs.
    pub late_policy: String,
    /// The worst output's tail RMS error in sim.
    pub sim_rms: f64,
    /// The worst output's tail RMS error of each real run (NaN: unbounded or aborted).
    pub real_rms: Vec<f64>,
    /// Their mean over `sim_rms`.
    pub ratio: f64,
    /// (max − min) / mean of `real_rms`.
    pub spread: f64,
    /// Each run stayed bounded and was not aborted.
    pub bounded: Vec<bool>,
    /// Each run's late commands (plant.json's `late_commands`).
    pub late_commands: Vec<u64>,
    /// Each run's overruns.
    pub overruns: Vec<u64>,
    /// Each run's plant watchdog trips.
    pub safe_trips: Vec<u64>,
    /// Each run's directory.
    pub dirs: Vec<PathBuf>,
}

/// A point to run: the item, the re-entry rule, the late policy and the delay feed.
#[derive(Debug, Clone)]
struct Job {
    item: Option<Item>,
    reentry: ReentryRule,
    late: LatePolicy,
    feed: DelayFeed,
}

fn ms(x: f64) -> Duration {
    Duration::from_secs_f64(x * 1e-3)
}

fn jobs(grid: Grid, period: Duration) -> Vec<Job> {
    let mut out = Vec::new();
    let t = period.as_secs_f64() * 1e3;
    let job = |item, reentry, late, feed| Job {
        item: Some(item),
        reentry,
        late,
        feed,
    };
    let (discard, next) = (LatePolicy::Discard, LatePolicy::ApplyNext);
    let (own, applied) = (DelayFeed::Own, DelayFeed::Applied);
    if matches!(grid, Grid::Stall | Grid::All) {
        for reentry in [ReentryRule::Align, ReentryRule::None] {
            for onset in [2u64, 4, 6, 8] {
                for g in [5u32, 10, 20, 50, 100, 200] {
                    let item = Item::StallPlant {
                        at: Duration::from_secs(onset),
                        length: period * g,
                    };
                    out.push(job(item, reentry, discard, own));
                }
            }
        }
    }
    if matches!(grid, Grid::Dropout | Grid::All) {
        for late in [discard, next] {
            for p in [0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9] {
                out.push(job(Item::DropY(p), ReentryRule::Align, late, own));
                out.push(job(Item::DropV(p), ReentryRule::Align, late, own));
            }
        }
    }
    if matches!(grid, Grid::Delay | Grid::All) {
        let sizes = [0.1, 0.25, 0.4, 0.5, 0.75, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0];
        for (late, feed) in [(discard, own), (next, own), (next, applied)] {
            for f in sizes {
                out.push(job(Item::DelayV(ms(f * t)), ReentryRule::Align, late, feed));
                if feed == own {
                    out.push(job(
                        Item::JitterV(ms(f * t)),
                        ReentryRule::Align,
                        late,
                        feed,
                    ));
                }
            }
        }
    }
    out
}

/// The window of a point's peak: a stall from its end (the resume), another timed fault from
/// its onset, for 0.5 s; faults without a time: the whole run.
fn peak_window(item: Option<&Item>, duration_s: f64) -> (f64, f64) {
    match item {
        Some(Item::StallPlant { at, length }) | Some(Item::StallController { at, length }) => {
            let t0 = (*at + *length).as_secs_f64();
            (t0, t0 + 0.5)
        }
        _ => (0.0, duration_s),
    }
}

fn peak(o: &SimOutcome, layout: &TraceLayout, i: usize, (t0, t1): (f64, f64)) -> f64 {
    o.trace
        .rows()
        .filter(|r| r[layout.t()] >= t0 - 1e-9 && r[layout.t()] <= t1 + 1e-9)
        .map(|r| r[layout.v(i)].abs())
        .fold(0.0, f64::max)
}

fn point(job: &Job, o: &SimOutcome, base: Option<&SimOutcome>, period: Duration) -> Point {
    let r: &Report = &o.report;
    let layout = &o.layout;
    let window = peak_window(job.item.as_ref(), r.duration_s);
    let commands = r
        .commands
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let p = peak(o, layout, i, window);
            let (w, e) = base.map_or((p, p), |b| {
                (
                    peak(b, &b.layout, i, window),
                    peak(b, &b.layout, i, (1.0, r.duration_s)),
                )
            });
            CommandPoint {
                name: c.name.clone(),
                max_abs: c.max_abs.unwrap_or(f64::NAN),
                peak_abs: p,
                peak_window: p / w,
                peak_envelope: p / e,
            }
        })
        .collect();
    Point {
        fault: job.item.map(|i| i.text()).unwrap_or_default(),
        size: job.item.map_or(0.0, |i| i.size()),
        ticks: job
            .item
            .and_then(|i| i.window(period))
            .map(|w| w.end - w.start),
        reentry: job.reentry.to_string(),
        late_policy: job.late.to_string(),
        delay_feed: job.feed.to_string(),
        safe_trips: r
            .faults
            .iter()
            .flatten()
            .filter(|f| f.kind == fuzzloop_faults::FaultKind::ControllerLost)
            .map(|f| f.count)
            .sum(),
        outputs: r
            .outputs
            .iter()
            .map(|x| OutputPoint {
                name: x.name.clone(),
                max_abs_err: x.max_abs_err.unwrap_or(f64::NAN),
                rms_err: x.rms_err.unwrap_or(f64::NAN),
            })
            .collect(),
        commands,
        bounded: r.bounded,
    }
}

fn run_job(cfg: &LoadedConfig, settings: &SimSettings, job: &Job) -> Result<SimOutcome, ToolError> {
    let mut cfg = cfg.clone();
    cfg.file.loop_.reentry = job.reentry;
    cfg.file.loop_.late_policy = job.late;
    cfg.file.loop_.delay_feed = job.feed;
    let spec = match job.item {
        Some(i) => InjectSpec::parse(&i.text()).map_err(|e| ToolError::Usage(e.to_string()))?,
        None => InjectSpec::default(),
    };
    Ok(sim::run_injected(&cfg, settings, &spec)?)
}

/// Runs the sweep and writes its files; returns the directory.
pub fn sweep<W: Write>(args: &SweepArgs, out: &mut W) -> Result<PathBuf, ToolError> {
    let started = std::time::Instant::now();
    let cfg = sim::load(&args.choice)?;
    let settings = SimSettings::new(&cfg.file, None, args.duration)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| fuzzloop_rt::out_dir::default_out_dir("sweep"));
    crate::runner::out::prepare_out(&dir, args.force)?;
    std::fs::create_dir_all(&dir).map_err(|e| ToolError::io(&dir, e))?;
    let base_job = Job {
        item: None,
        reentry: cfg.file.loop_.reentry,
        late: cfg.file.loop_.late_policy,
        feed: cfg.file.loop_.delay_feed,
    };
    let base = run_job(&cfg, &settings, &base_job)?;
    let jobs = jobs(args.grid, settings.period);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.len().max(1));
    let mut results: Vec<Option<Result<Point, ToolError>>> =
        (0..jobs.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(i) else { break };
                        let p = run_job(&cfg, &settings, job)
                            .map(|o| point(job, &o, Some(&base), settings.period));
                        mine.push((i, p));
                        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                        progress(d, jobs.len(), workers, started);
                    }
                    mine
                })
            })
            .collect();
        for h in handles {
            for (i, p) in h.join().expect("a sweep worker panicked") {
                results[i] = Some(p);
            }
        }
    });
    eprintln!();
    let points = results
        .into_iter()
        .map(|p| p.expect("every point ran"))
        .collect::<Result<Vec<_>, _>>()?;
    let real = if args.real {
        Some(real_points(args, &cfg, &settings, &dir)?)
    } else {
        None
    };
    let file = SweepFile {
        schema_version: 1,
        example: cfg
            .source
            .example()
            .unwrap_or_else(|| cfg.file.name.clone()),
        baseline: point(&base_job, &base, None, settings.period),
        command_deadline_s: cfg.file.loop_.command_deadline * settings.period_s(),
        points,
        wall_time_s: started.elapsed().as_secs_f64(),
        real,
    };
    let json = serde_json::to_string_pretty(&file).expect("sweep.json serialises");
    let path = dir.join("sweep.json");
    std::fs::write(&path, json + "\n").map_err(|e| ToolError::io(&path, e))?;
    let md = markdown(&file);
    let path = dir.join("sweep.md");
    std::fs::write(&path, &md).map_err(|e| ToolError::io(&path, e))?;
    if !args.no_plots {
        plot_axes(&dir, &file)?;
    }
    out.write_all(md.as_bytes())
        .map_err(|e| ToolError::io(&dir, e))?;
    Ok(dir)
}

/// The progress bar on stderr: `sweep [#######.............] 40/135 points, 2 threads, 12 s`.
fn progress(done: usize, total: usize, workers: usize, started: std::time::Instant) {
    const WIDTH: usize = 30;
    let filled = WIDTH * done / total.max(1);
    eprint!(
        "\rsweep [{}{}] {done}/{total} points, {workers} threads, {:.0} s",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        started.elapsed().as_secs_f64()
    );
}

/// The worst ratio over the commands.
fn worst(p: &Point, f: impl Fn(&CommandPoint) -> f64) -> f64 {
    p.commands.iter().map(f).fold(0.0, f64::max)
}

/// The worst tail RMS ratio over the outputs.
fn rms_ratio(p: &Point, base: &Point) -> f64 {
    p.outputs
        .iter()
        .zip(&base.outputs)
        .map(|(a, b)| a.rms_err / b.rms_err)
        .fold(0.0, f64::max)
}

/// `--real`'s jobs: the undisturbed loop, then per axis of `grid` one mid-size point bounded in
/// sim on both examples (docs/tolerance.md): a 50-tick plant stall at half the run, 10 % loss of
/// samples and of commands, and a delay and a jitter of two periods under `apply-next` (past the
/// deadline: under `discard` that is the cliff, no tracking to compare).
fn real_jobs(grid: Grid, period: Duration, duration: Duration) -> Vec<Job> {
    let job = |item, late| Job {
        item,
        reentry: ReentryRule::Align,
        late,
        feed: DelayFeed::Own,
    };
    let (discard, next) = (LatePolicy::Discard, LatePolicy::ApplyNext);
    let mut out = vec![job(None, discard)];
    if matches!(grid, Grid::Stall | Grid::All) {
        let half = Duration::from_millis((duration.as_millis() / 2) as u64);
        out.push(job(
            Some(Item::StallPlant {
                at: half,
                length: period * 50,
            }),
            discard,
        ));
    }
    if matches!(grid, Grid::Dropout | Grid::All) {
        out.push(job(Some(Item::DropY(0.1)), discard));
        out.push(job(Some(Item::DropV(0.1)), discard));
    }
    if matches!(grid, Grid::Delay | Grid::All) {
        out.push(job(Some(Item::DelayV(period * 2)), next));
        out.push(job(Some(Item::JitterV(period * 2)), next));
    }
    out
}

/// The machine's load average (zeros where /proc/loadavg cannot be read).
fn load_average() -> [f64; 3] {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut it = text.split_whitespace().map(|x| x.parse().unwrap_or(0.0));
    [
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
    ]
}

/// The worst output's tail RMS error of a report (NaN: unbounded or aborted).
fn worst_rms(r: &Report) -> f64 {
    if !r.bounded || r.aborted.is_some() {
        return f64::NAN;
    }
    r.outputs
        .iter()
        .map(|o| o.rms_err.unwrap_or(f64::NAN))
        .fold(0.0, f64::max)
}

/// One real run of `job`: `fuzzloop run` with the job's `--inject`, its late policy written into
/// the effective config, into `dir`, quietly (the daemons' lines stay in their logs).
fn real_run(
    args: &SweepArgs,
    job: &Job,
    dir: &Path,
    loop_name: String,
    bins: &crate::run::DaemonBins,
    stop: &fuzzloop_rt::shutdown::Shutdown,
) -> Result<Report, ToolError> {
    let run_args = crate::args::RunArgs {
        choice: args.choice.clone(),
        duration: args.duration,
        out: Some(dir.to_path_buf()),
        force: true,
        loop_name: Some(loop_name),
        no_plots: true,
        no_floor: true,
        inject: job
            .item
            .map(|i| InjectSpec::parse(&i.text()))
            .transpose()
            .map_err(|e| ToolError::Usage(e.to_string()))?,
        ..Default::default()
    };
    let mut plan = crate::run::plan(&run_args)?;
    plan.cfg.file.loop_.late_policy = job.late;
    let mut doc: toml::Table = plan
        .config_text
        .parse()
        .map_err(|e| ToolError::Usage(format!("the effective config: {e}")))?;
    if let Some(toml::Value::Table(l)) = doc.get_mut("loop") {
        l.insert(
            "late_policy".into(),
            toml::Value::String(job.late.to_string()),
        );
    }
    plan.config_text = toml::to_string(&doc)
        .map_err(|e| ToolError::Usage(format!("the effective config: {e}")))?;
    crate::runner::out::prepare_out(dir, true)?;
    let console = crate::runner::supervise::Console::quiet();
    Ok(crate::run::execute(&plan, bins, stop, &console)?.report)
}

/// `--real`: every job of [`real_jobs`] `--repeats` times over the daemons and once in sim, into
/// `dir/real/`, with a progress line as the sim sweep's.
fn real_points(
    args: &SweepArgs,
    cfg: &LoadedConfig,
    settings: &SimSettings,
    dir: &Path,
) -> Result<RealSection, ToolError> {
    let bins = crate::run::DaemonBins::of_this_build()?;
    let stop = fuzzloop_rt::shutdown::Shutdown::install()
        .map_err(|e| ToolError::Daemon(format!("cannot install the signal handlers: {e}")))?;
    let jobs = real_jobs(args.grid, settings.period, settings.duration);
    let total = jobs.len() * args.repeats as usize;
    let started = std::time::Instant::now();
    let load_before = load_average();
    let mut points = Vec::new();
    let mut done = 0;
    for (j, job) in jobs.iter().enumerate() {
        let sim_rms = worst_rms(&run_job(cfg, settings, job)?.report);
        let mut p = RealPoint {
            fault: job.item.map(|i| i.text()).unwrap_or_default(),
            late_policy: job.late.to_string(),
            sim_rms,
            real_rms: Vec::new(),
            ratio: f64::NAN,
            spread: f64::NAN,
            bounded: Vec::new(),
            late_commands: Vec::new(),
            overruns: Vec::new(),
            safe_trips: Vec::new(),
            dirs: Vec::new(),
        };
        for r in 0..args.repeats {
            let run_dir = dir.join("real").join(format!("p{j}-r{r}"));
            let name = format!("sweep-real-{}-{j}-{r}", std::process::id());
            let report = real_run(args, job, &run_dir, name, &bins, &stop)?;
            p.real_rms.push(worst_rms(&report));
            p.bounded.push(report.bounded && report.aborted.is_none());
            p.late_commands.push(report.late_commands.unwrap_or(0));
            p.overruns.push(report.overruns.unwrap_or(0));
            p.safe_trips.push(
                report
                    .faults
                    .iter()
                    .flatten()
                    .filter(|f| f.kind == fuzzloop_faults::FaultKind::ControllerLost)
                    .map(|f| f.count)
                    .sum(),
            );
            p.dirs.push(run_dir);
            done += 1;
            real_progress(done, total, started);
            if stop.requested() {
                return Err(ToolError::Daemon("sweep --real interrupted".into()));
            }
        }
        let n = p.real_rms.len() as f64;
        let mean = p.real_rms.iter().sum::<f64>() / n;
        let (lo, hi) = p
            .real_rms
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        p.ratio = mean / p.sim_rms;
        p.spread = (hi - lo) / mean;
        points.push(p);
    }
    eprintln!();
    Ok(RealSection {
        repeats: args.repeats,
        duration_s: settings.duration.as_secs_f64(),
        load_before,
        load_after: load_average(),
        points,
    })
}

/// The real runs' progress line on stderr, as the sim sweep's.
fn real_progress(done: usize, total: usize, started: std::time::Instant) {
    const WIDTH: usize = 30;
    let filled = WIDTH * done / total.max(1);
    eprint!(
        "\rsweep --real [{}{}] {done}/{total} runs, {:.0} s",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        started.elapsed().as_secs_f64()
    );
}

/// `sweep.md`'s real points beside sim's.
fn real_section(s: &mut String, f: &SweepFile) {
    use std::fmt::Write as _;
    let Some(r) = &f.real else { return };
    let _ = writeln!(
        s,
        "## Over the daemons (`--real`)\n\n{} runs of {} s per point; load average {:.2} / {:.2} / {:.2} before, {:.2} / {:.2} / {:.2} after. \
         Worst output's tail RMS error; ratio = mean of the runs / sim; spread = (max − min) / mean of the runs.\n\n\
         | fault | late_policy | sim | runs | ratio | spread | within 10 % | late commands | overruns | safe trips |\n|---|---|---|---|---|---|---|---|---|---|",
        r.repeats,
        r.duration_s,
        r.load_before[0],
        r.load_before[1],
        r.load_before[2],
        r.load_after[0],
        r.load_after[1],
        r.load_after[2]
    );
    let list = |v: &[u64]| {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    for p in &r.points {
        let runs = p
            .real_rms
            .iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ");
        let fault = if p.fault.is_empty() {
            "(none)".to_string()
        } else {
            format!("`{}`", p.fault)
        };
        let _ = writeln!(
            s,
            "| {fault} | {} | {:.4} | {runs} | {:.3} | {:.1} % | {} | {} | {} | {} |",
            p.late_policy,
            p.sim_rms,
            p.ratio,
            100.0 * p.spread,
            if (p.ratio - 1.0).abs() <= 0.1 {
                "yes"
            } else {
                "**no**"
            },
            list(&p.late_commands),
            list(&p.overruns),
            list(&p.safe_trips)
        );
    }
    let _ = writeln!(s);
}

/// `sweep.md`: the stall table (peak ratios, same window and envelope, both re-entry rules), the
/// other axes, and where each degrades.
pub fn markdown(f: &SweepFile) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "# fuzzloop sweep: {}\n", f.example);
    let b = &f.baseline;
    let _ = writeln!(
        s,
        "Baseline (nothing injected): tail RMS {}; peak |v| over [1 s, D] {}.\n",
        b.outputs
            .iter()
            .map(|o| format!("{} {:.4}", o.name, o.rms_err))
            .collect::<Vec<_>>()
            .join(", "),
        b.commands
            .iter()
            .map(|c| format!("{} {:.2}", c.name, c.peak_abs))
            .collect::<Vec<_>>()
            .join(", ")
    );
    stalls_section(&mut s, f);
    others_section(&mut s, f);
    degradation_section(&mut s, f);
    cliff_section(&mut s, f);
    real_section(&mut s, f);
    s
}

/// `sweep.md`'s plant stalls: per re-entry rule, a table of gap against onset.
fn stalls_section(s: &mut String, f: &SweepFile) {
    use std::fmt::Write as _;
    let b = &f.baseline;
    let stalls: Vec<&Point> = f.points.iter().filter(|p| p.ticks.is_some()).collect();
    if stalls.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Plant stalls\n\nEach cell: the worst command's peak |v| over [resume, resume + 0.5 s] \
         against the undisturbed run's peak over the same window / over [1 s, D] (its \
         envelope), then the worst output's tail RMS against undisturbed. Unbounded runs are \
         marked.\n"
    );
    let mut onsets: Vec<String> = Vec::new();
    for p in &stalls {
        let onset = p.fault.split(['@', '+']).nth(1).unwrap_or("").to_string();
        if !onsets.contains(&onset) {
            onsets.push(onset);
        }
    }
    for reentry in ["align", "none"] {
        let _ = writeln!(s, "### `loop.reentry = \"{reentry}\"`\n");
        let _ = writeln!(
            s,
            "| gap (ticks) | {} |\n|---|{}",
            onsets
                .iter()
                .map(|o| format!("onset {o}"))
                .collect::<Vec<_>>()
                .join(" | "),
            "---|".repeat(onsets.len())
        );
        let mut gaps: Vec<u64> = stalls.iter().filter_map(|p| p.ticks).collect();
        gaps.sort_unstable();
        gaps.dedup();
        for g in gaps {
            let cells: Vec<String> = onsets
                .iter()
                .map(|o| {
                    stalls
                        .iter()
                        .find(|p| {
                            p.reentry == reentry
                                && p.ticks == Some(g)
                                && p.fault.contains(&format!("@{o}+"))
                        })
                        .map_or("–".into(), |p| {
                            if !p.bounded {
                                return "unbounded".into();
                            }
                            format!(
                                "{:.2}× / {:.2}×, RMS {:.3}",
                                worst(p, |c| c.peak_window),
                                worst(p, |c| c.peak_envelope),
                                rms_ratio(p, b)
                            )
                        })
                })
                .collect();
            let _ = writeln!(s, "| {g} | {} |", cells.join(" | "));
        }
        let _ = writeln!(s);
    }
}

/// `sweep.md`'s loss, delay and jitter: one row per fault.
fn others_section(s: &mut String, f: &SweepFile) {
    use std::fmt::Write as _;
    let b = &f.baseline;
    let others: Vec<&Point> = f.points.iter().filter(|p| p.ticks.is_none()).collect();
    if others.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Loss, delay and jitter\n\nPeak |v| over the whole run against the undisturbed run's; \
         tail figures over the tail window. `late_policy`: what the plant does with a command \
         past its deadline; `delay_feed`: what the controller's observer integrates over a \
         tick where another command applied.\n\n\
         | fault | late_policy | delay_feed | bounded | worst tail RMS / undisturbed | worst tail max / undisturbed | worst peak \\|v\\| / undisturbed | safe trips |\n|---|---|---|---|---|---|---|---|"
    );
    for p in &others {
        if p.bounded {
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | yes | {:.3} | {:.3} | {:.2} | {} |",
                p.fault,
                p.late_policy,
                p.delay_feed,
                rms_ratio(p, b),
                max_ratio(p, b),
                worst(p, |c| c.peak_window),
                p.safe_trips
            );
        } else {
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | **no** | – | – | – | {} |",
                p.fault, p.late_policy, p.delay_feed, p.safe_trips
            );
        }
    }
    let _ = writeln!(s);
}

/// `sweep.md`'s first degraded size of each axis.
fn degradation_section(s: &mut String, f: &SweepFile) {
    use std::fmt::Write as _;
    let b = &f.baseline;
    let _ = writeln!(
        s,
        "## Where each axis degrades\n\nThe first size at which the worst output's tail RMS exceeds \
         1.1× undisturbed, or peak |v| exceeds 1.5× undisturbed (over the same window: the whole \
         run for loss, delay and jitter), or the run is unbounded, whichever comes first; the \
         plots mark it.\n"
    );
    for (axis, variant) in axes(f) {
        let pts = axis_points(f, &axis, &variant);
        let why = |p: &Point| {
            if !p.bounded {
                "unbounded".to_string()
            } else {
                format!(
                    "tail RMS {:.3}×, peak {:.2}×",
                    rms_ratio(p, b),
                    worst(p, |c| c.peak_window)
                )
            }
        };
        let _ = writeln!(
            s,
            "- `{axis}` ({variant}): {}",
            degraded(&pts, b).map_or("not within the grid".to_string(), |p| format!(
                "at `{}` ({})",
                p.fault,
                why(p)
            ))
        );
    }
}

/// `sweep.md`'s command-deadline cliff: per late policy, the fixed delays either side of the deadline.
fn cliff_section(s: &mut String, f: &SweepFile) {
    use std::fmt::Write as _;
    let b = &f.baseline;
    let others: Vec<&Point> = f.points.iter().filter(|p| p.ticks.is_none()).collect();
    let delays: Vec<&Point> = others
        .iter()
        .copied()
        .filter(|p| p.fault.starts_with("delay-"))
        .collect();
    if delays.is_empty() {
        return;
    }
    let dl = f.command_deadline_s;
    let _ = writeln!(
        s,
        "\n## The command-deadline cliff\n\nA command whose delays reach `loop.command_deadline`·T = \
         {:.3} ms misses its own tick. With a fixed delay that is every command from that size \
         on. Per late policy, the last fixed delay below the deadline and the first at or \
         past it:\n",
        dl * 1e3
    );
    for (policy, feed) in [
        ("discard", "own"),
        ("apply-next", "own"),
        ("apply-next", "applied"),
    ] {
        let pts: Vec<&Point> = delays
            .iter()
            .copied()
            .filter(|p| p.late_policy == policy && p.delay_feed == feed)
            .collect();
        if pts.is_empty() {
            continue;
        }
        let desc = |p: Option<&&Point>| {
            p.map_or("–".to_string(), |p| {
                if p.bounded {
                    format!(
                        "`{}`: tail RMS {:.3}×, peak {:.2}×, {} safe trips",
                        p.fault,
                        rms_ratio(p, b),
                        worst(p, |c| c.peak_window),
                        p.safe_trips
                    )
                } else {
                    format!("`{}`: unbounded, {} safe trips", p.fault, p.safe_trips)
                }
            })
        };
        let below = pts.iter().rev().find(|p| p.size < dl - 1e-12);
        let past = pts.iter().find(|p| p.size >= dl - 1e-12);
        let _ = writeln!(
            s,
            "- {policy}, delay_feed {feed}: below {}; at or past {}",
            desc(below),
            desc(past)
        );
    }
}
/// The first degraded point of an axis's points (sorted by size): tail RMS over 1.1×, peak over
/// 1.5×, or unbounded.
fn degraded<'a>(pts: &[&'a Point], base: &Point) -> Option<&'a Point> {
    pts.iter()
        .copied()
        .find(|p| !p.bounded || rms_ratio(p, base) > 1.1 || worst(p, |c| c.peak_window) > 1.5)
}

/// The worst tail max |e| ratio over the outputs.
fn max_ratio(p: &Point, base: &Point) -> f64 {
    p.outputs
        .iter()
        .zip(&base.outputs)
        .map(|(a, b)| a.max_abs_err / b.max_abs_err)
        .fold(0.0, f64::max)
}

/// The setting a point's axis is swept under: the re-entry rule for stalls, the late policy
/// (and a non-default delay feed) otherwise.
fn variant(p: &Point) -> String {
    if p.ticks.is_some() {
        format!("reentry {}", p.reentry)
    } else if p.delay_feed == "own" {
        p.late_policy.clone()
    } else {
        format!("{}, delay_feed {}", p.late_policy, p.delay_feed)
    }
}

/// The fault axes of a sweep: (item name with its onset for stalls, variant).
fn axes(f: &SweepFile) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for p in &f.points {
        let a = (axis_of(p), variant(p));
        if !out.contains(&a) {
            out.push(a);
        }
    }
    out
}

fn axis_of(p: &Point) -> String {
    match p.fault.split_once('+') {
        Some((head, _)) => head.to_string(),
        None => p.fault.split('=').next().unwrap_or("").to_string(),
    }
}

fn axis_points<'a>(f: &'a SweepFile, axis: &str, variant_: &str) -> Vec<&'a Point> {
    let mut pts: Vec<&Point> = f
        .points
        .iter()
        .filter(|p| axis_of(p) == axis && variant(p) == variant_)
        .collect();
    pts.sort_by(|a, b| a.size.total_cmp(&b.size));
    pts
}

/// The plot a fault kind goes on: `stall`, `dropout` or `delay` (fixed delay and jitter together).
fn plot_group(fault: &str) -> &'static str {
    if fault.starts_with("stall") {
        "stall"
    } else if fault.starts_with("drop") {
        "dropout"
    } else {
        "delay"
    }
}

/// The lines' colours, distinct from the deadline's red.
const COLORS: [plotters::style::RGBColor; 8] = [
    plotters::style::RGBColor(31, 119, 180),
    plotters::style::RGBColor(255, 127, 14),
    plotters::style::RGBColor(44, 160, 44),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(140, 86, 75),
    plotters::style::RGBColor(23, 190, 207),
    plotters::style::RGBColor(127, 127, 127),
    plotters::style::RGBColor(188, 189, 34),
];

/// A plotted point: size, tail RMS ratio, tail max ratio, peak ratio, bounded.
type Plotted = (f64, f64, f64, f64, bool);
/// A plotted line: its label, its points, and the index of its degradation point.
type Series = (String, Vec<Plotted>, Option<usize>);

/// One PNG per fault group (`sweep-stall.png`, `sweep-dropout.png`, `sweep-delay.png`): worst
/// tail RMS, worst tail max and worst peak |v| against the undisturbed run's, against the
/// fault's size; each line's degradation point ringed, unbounded points as crosses at the top,
/// and on the delay plot the command deadline.
fn plot_axes(dir: &Path, f: &SweepFile) -> Result<(), ToolError> {
    use plotters::prelude::*;
    let mut groups: Vec<&'static str> = Vec::new();
    for p in &f.points {
        let g = plot_group(&p.fault);
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    for group in groups {
        let path = dir.join(format!("sweep-{group}.png"));
        let root = BitMapBackend::new(&path, (1100, 1100)).into_drawing_area();
        let perr = |e: &dyn std::fmt::Display| {
            ToolError::Plot(crate::runner::plot::PlotError {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        };
        root.fill(&WHITE).map_err(|e| perr(&e))?;
        let series = plot_series(f, group);
        let xs = series.iter().flat_map(|(_, p, _)| p.iter().map(|q| q.0));
        let (lo, hi) = xs.fold((f64::MAX, f64::MIN), |(l, h), x| (l.min(x), h.max(x)));
        if lo > hi {
            continue;
        }
        let (x0, x1) = (lo * 0.8, hi * 1.25);
        let areas = root.split_evenly((3, 1));
        for (ai, area) in areas.iter().enumerate() {
            draw_panel(area, &path, f, group, ai, &series, (x0, x1))?;
        }
        root.present().map_err(|e| perr(&e))?;
    }
    Ok(())
}

/// The lines of one plot group: every axis of the group, its points as ratios to the
/// undisturbed run, and its degradation point.
fn plot_series(f: &SweepFile, group: &str) -> Vec<Series> {
    axes(f)
        .into_iter()
        .filter(|(a, _)| plot_group(a) == group)
        .map(|(a, v)| {
            let pts = axis_points(f, &a, &v);
            let first = degraded(&pts, &f.baseline)
                .and_then(|d| pts.iter().position(|p| std::ptr::eq(*p, d)));
            let plotted = pts
                .iter()
                .map(|p| {
                    (
                        p.size.max(1e-9),
                        rms_ratio(p, &f.baseline),
                        max_ratio(p, &f.baseline),
                        worst(p, |c| c.peak_window),
                        p.bounded,
                    )
                })
                .collect();
            (format!("{a} ({v})"), plotted, first)
        })
        .collect()
}

/// Draws panel `ai` of a group's plot (0: tail RMS, 1: tail max, 2: peak |v|) into `area`:
/// the lines, the unbounded points, the degradation rings, the limit and, for delays, the
/// command deadline.
fn draw_panel(
    area: &plotters::drawing::DrawingArea<
        plotters::prelude::BitMapBackend<'_>,
        plotters::coord::Shift,
    >,
    path: &Path,
    f: &SweepFile,
    group: &str,
    ai: usize,
    series: &[Series],
    (x0, x1): (f64, f64),
) -> Result<(), ToolError> {
    use plotters::prelude::*;
    let perr = |e: &dyn std::fmt::Display| {
        ToolError::Plot(crate::runner::plot::PlotError {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    };
    let (what, limit) = match ai {
        0 => ("worst tail RMS error / undisturbed", 1.1),
        1 => ("worst tail max |error| / undisturbed", f64::NAN),
        _ => ("worst peak |v| / undisturbed", 1.5),
    };
    let pick = |q: &Plotted| match ai {
        0 => q.1,
        1 => q.2,
        _ => q.3,
    };
    let ymax = series
        .iter()
        .flat_map(|(_, p, _)| p.iter().filter(|q| q.4).map(pick))
        .filter(|y| y.is_finite())
        .fold(2.0, f64::max)
        .min(1e4);
    let top = ymax * 1.5;
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("{}: {group}, {what}", f.example),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d((x0..x1).log_scale(), (0.5..top * 1.1).log_scale())
        .map_err(|e| perr(&e))?;
    chart
        .configure_mesh()
        .x_desc(if group == "dropout" {
            "probability"
        } else {
            "size (s)"
        })
        .draw()
        .map_err(|e| perr(&e))?;
    for (si, (name, pts, first)) in series.iter().enumerate() {
        let color = COLORS[si % COLORS.len()].to_rgba();
        let line: Vec<(f64, f64)> = pts
            .iter()
            .filter(|q| q.4)
            .map(|q| (q.0, pick(q).clamp(0.5, ymax)))
            .collect();
        chart
            .draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))
            .map_err(|e| perr(&e))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color));
        chart
            .draw_series(line.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(|e| perr(&e))?;
        chart
            .draw_series(
                pts.iter()
                    .filter(|q| !q.4)
                    .map(|q| Cross::new((q.0, top), 6, color.stroke_width(2))),
            )
            .map_err(|e| perr(&e))?;
        if let Some(&q) = first.and_then(|i| pts.get(i)) {
            let y = if q.4 { pick(&q).clamp(0.5, ymax) } else { top };
            chart
                .draw_series([Circle::new((q.0, y), 9, color.stroke_width(2))])
                .map_err(|e| perr(&e))?;
        }
    }
    if limit.is_finite() {
        chart
            .draw_series(LineSeries::new([(x0, limit), (x1, limit)], BLACK.mix(0.4)))
            .map_err(|e| perr(&e))?;
    }
    if group == "delay" {
        let d = f.command_deadline_s;
        chart
            .draw_series(DashedLineSeries::new(
                [(d, 0.5), (d, top * 1.1)],
                6,
                4,
                RED.mix(0.7).stroke_width(2),
            ))
            .map_err(|e| perr(&e))?
            .label(format!(
                "command deadline {:.2} ms (discard: every command late)",
                d * 1e3
            ))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED));
    }
    if ai != 0 {
        return Ok(());
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::MiddleLeft)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| perr(&e))?;
    Ok(())
}
