//! `fuzzloop soak --duration 10m`: the real-time loop of `fuzzloop run`, watched for slow drift.
//!
//! The loop runs exactly as `fuzzloop run` runs it ([`crate::run::execute`], on a thread of its
//! own: the same daemons, the same supervision, the same merged `trace.csv`, `report.json` and
//! plots). Meanwhile, every `--every` (default 10 s) the soak samples both daemons from `/proc`:
//!
//! - resident memory, `VmRSS` of `/proc/<pid>/status`;
//! - open file descriptors, the entries of `/proc/<pid>/fd`;
//! - CPU time, `utime + stime` of `/proc/<pid>/stat`, as a percentage of one core over the window.
//!
//! (No sample is taken in the last half interval of the planned duration, when the daemons may
//! already be tearing down.)
//!
//! At the end it reads the daemons' latency interval logs (`plant.hlog`, `controller.hlog`, one
//! interval per second) and cuts them into the same windows: p50, p99, p99.9 and max of every
//! phase per window. Then it fits a least-squares line through each series and reports its slope
//! per minute ([`Trend`]), prints a table, and writes `soak.json` ([`SoakReport`]) next to the
//! run's files.
//!
//! **Reading the figures.** The daemons keep the whole trace (a row and one raw latency sample
//! per phase, per tick: `recording_bytes_per_tick` of their JSON, about 130–150 bytes for
//! Example 1) in memory allocated *and pre-faulted* before the first tick
//! ([`fuzzloop_rt::memory::prefault`]), so their RSS is at its full size from the start and
//! must stay flat: the soak reports the slope as `rss_bytes_per_tick`, and any growth there is
//! memory the loop takes as it runs (a leak, or pages faulted in the loop). Open file
//! descriptors and threads must be flat (slope 0), and so should the windowed latencies.
//!
//! This is not part of CI (`--duration 10m` takes ten minutes); the README has a result.

use crate::args::{ConfigChoice, RunArgs, WaitArg, parse_duration_arg};
use crate::error::ToolError;
use crate::run::{self, DaemonBins, RunOutcome};
use crate::runner::supervise::Console;
use clap::Args;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::{Percentiles, read_interval_log_file};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The two daemons, by role and binary name (`/proc/<pid>/comm`).
pub const DAEMONS: [(&str, &str); 2] = [
    ("plant", "plant-daemon"),
    ("controller", "controller-daemon"),
];

/// `fuzzloop soak`.
#[derive(Debug, Clone, Args)]
pub struct SoakArgs {
    /// The config.
    #[command(flatten)]
    pub choice: ConfigChoice,
    /// How long to soak, with a unit (`10m`).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, default_value = "10m", allow_hyphen_values = true)]
    pub duration: Duration,
    /// The control period T, with a unit; default: the config's run.period (1 kHz).
    #[arg(long, value_name = "PERIOD", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub period: Option<Duration>,
    /// How often the daemons are sampled.
    #[arg(long, value_name = "INTERVAL", value_parser = parse_duration_arg, default_value = "10s", allow_hyphen_values = true)]
    pub every: Duration,
    /// How the controller waits for each sample; default: the config's loop.wait.
    #[arg(long, value_enum, value_name = "WAIT")]
    pub wait: Option<WaitArg>,
    /// The loop name; default: the config's loop.name.
    #[arg(long, value_name = "NAME")]
    pub loop_name: Option<String>,
    /// Where to write; default runs/soak-<UTC timestamp>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into a non-empty --out: the files fuzzloop writes there (docs/files.md) are removed
    /// first, anything else is left. Without it a non-empty --out is refused (exit 2).
    #[arg(long)]
    pub force: bool,
    /// Do not draw the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

/// One process's figures at one instant, from `/proc`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProcSample {
    /// `VmRSS`, in kB.
    pub rss_kb: u64,
    /// Entries of `/proc/<pid>/fd`.
    pub fds: u64,
    /// Threads (`Threads` of `/proc/<pid>/status`).
    pub threads: u64,
    /// `utime + stime`, in seconds.
    pub cpu_s: f64,
}

/// Reads `pid`'s [`ProcSample`]; `None` when the process is gone (or `/proc` unreadable).
pub fn sample_proc(pid: u32) -> Option<ProcSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some(ProcSample {
        rss_kb: field("VmRSS:")?,
        fds,
        threads: field("Threads:").unwrap_or(0),
        cpu_s: proc_cpu_s(pid)?,
    })
}

/// `utime + stime` of `/proc/<pid>/stat`, in seconds.
fn proc_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may contain spaces: count fields after it.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat(5); `rest` starts at field 3.
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let hz = if hz > 0 { hz as f64 } else { 100.0 };
    Some((utime + stime) / hz)
}

/// The direct children of this process (every thread's `/proc/<pid>/task/<tid>/children`) whose
/// command name is `comm` (compared as the kernel stores it, cut to 15 bytes).
pub fn own_children_named(comm: &str) -> Vec<u32> {
    let me = std::process::id();
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{me}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let Ok(s) = std::fs::read_to_string(t.path().join("children")) else {
            continue;
        };
        for pid in s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()) {
            let name = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
            // The kernel keeps the first 15 bytes of the name (`controller-daem`).
            if name.trim() == &comm[..comm.len().min(15)] {
                out.push(pid);
            }
        }
    }
    out
}

/// One daemon at one sampling instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DaemonSample {
    /// Its pid.
    pub pid: u32,
    /// The `/proc` figures.
    #[serde(flatten)]
    pub proc: ProcSample,
    /// CPU over the window since the previous sample, in % of one core (`None` for the first).
    pub cpu_pct: Option<f64>,
}

/// One sampling instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakSample {
    /// Seconds since the soak started.
    pub t_s: f64,
    /// Each daemon running at that instant, by role.
    pub daemons: BTreeMap<String, DaemonSample>,
}

/// The latency of one window, per phase, from the interval logs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatencyWindow {
    /// Window start, seconds of plant time.
    pub start_s: f64,
    /// Window end.
    pub end_s: f64,
    /// Per phase.
    pub phases: BTreeMap<String, Percentiles>,
}

/// A least-squares line through a series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fit {
    /// The slope, per minute.
    pub per_min: f64,
    /// The first and the last value of the series.
    pub first: f64,
    /// The last value.
    pub last: f64,
    /// How many points.
    pub points: usize,
}

/// Fits `y = a + b·t` by least squares over `(t in seconds, y)`; `None` with fewer than two
/// points or no spread in t. The slope is returned per minute.
pub fn fit(points: &[(f64, f64)]) -> Option<Fit> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let mt = points.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = points.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = points.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    Some(Fit {
        per_min: 60.0 * sxy / sxx,
        first: points[0].1,
        last: points[n - 1].1,
        points: n,
    })
}

/// The trends of one daemon.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trend {
    /// RSS, kB per minute.
    pub rss_kb: Option<Fit>,
    /// RSS growth per tick of the loop, in bytes: 0 when the loop takes no memory as it runs
    /// (its recording was reserved and pre-faulted before the first tick).
    pub rss_bytes_per_tick: Option<f64>,
    /// The recording's size per tick, from the daemon's JSON (`recording_bytes_per_tick`):
    /// what RSS would grow by per tick if the recording were not pre-faulted.
    pub recording_bytes_per_tick: Option<u64>,
    /// Open file descriptors per minute.
    pub fds: Option<Fit>,
    /// Threads per minute.
    pub threads: Option<Fit>,
    /// CPU % of one core, per minute.
    pub cpu_pct: Option<Fit>,
    /// Per phase this daemon records: the windowed p99 and max, in ns per minute.
    pub p99_ns: BTreeMap<String, Fit>,
    /// The windowed max, ns per minute.
    pub max_ns: BTreeMap<String, Fit>,
}

/// The `schema_version` of soak.json (contract.md, "JSON files").
pub const SCHEMA_VERSION: u32 = 1;

/// `soak.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The command line that reproduces the soak.
    pub command: String,
    /// The config's label.
    pub config: String,
    /// T in seconds.
    pub period_s: f64,
    /// The planned duration in seconds.
    pub duration_s: f64,
    /// The sampling interval in seconds.
    pub every_s: f64,
    /// The loop's wait strategy.
    pub wait: String,
    /// Every sample.
    pub samples: Vec<SoakSample>,
    /// The windowed latencies (both daemons' phases).
    pub latency_windows: Vec<LatencyWindow>,
    /// Each daemon's trends, by role.
    pub trend: BTreeMap<String, Trend>,
    /// The run's report fields that matter for a soak: ticks run, late commands, overruns,
    /// bounded, aborted, faults, the whole-run latencies.
    pub run: serde_json::Value,
}

/// What `fuzzloop soak` did.
#[derive(Debug, Clone)]
pub struct SoakOutcome {
    /// The run directory.
    pub dir: PathBuf,
    /// Whether the run stopped early (exit code 3).
    pub aborted: bool,
    /// The soak's report.
    pub report: SoakReport,
}

/// Which roles record which phases (the interval logs are read per daemon).
fn phases_of(role: &str) -> &'static [&'static str] {
    match role {
        "plant" => &["wake", "v_oneway", "control_delay"],
        _ => &["y_oneway", "compute"],
    }
}

/// Cuts the daemons' interval logs in `dir` into windows of `every_s` seconds.
pub fn latency_windows(dir: &Path, every_s: f64) -> Vec<LatencyWindow> {
    let mut acc: BTreeMap<u64, BTreeMap<String, Histogram<u64>>> = BTreeMap::new();
    for (role, _) in DAEMONS {
        let Ok(log) = read_interval_log_file(&dir.join(format!("{role}.hlog"))) else {
            continue;
        };
        for i in &log.intervals {
            let Some(tag) = i.tag.as_deref() else {
                continue;
            };
            let w = (i.start_s / every_s).floor().max(0.0) as u64;
            let phases = acc.entry(w).or_default();
            if !phases.contains_key(tag) {
                let Ok(h) = Histogram::<u64>::new(3) else {
                    continue;
                };
                phases.insert(tag.to_string(), h);
            }
            if let Some(h) = phases.get_mut(tag) {
                let _ = h.add(&i.histogram);
            }
        }
    }
    acc.into_iter()
        .map(|(w, phases)| LatencyWindow {
            start_s: w as f64 * every_s,
            end_s: (w + 1) as f64 * every_s,
            phases: phases
                .iter()
                .map(|(k, h)| (k.clone(), Percentiles::from_histogram(h)))
                .collect(),
        })
        .collect()
}

/// The trends of `role` over `samples` and `windows`; `ticks_per_s` converts RSS per second
/// into bytes per tick.
pub fn trend(
    role: &str,
    samples: &[SoakSample],
    windows: &[LatencyWindow],
    ticks_per_s: f64,
) -> Trend {
    let series = |f: &dyn Fn(&DaemonSample) -> Option<f64>| -> Vec<(f64, f64)> {
        samples
            .iter()
            .filter_map(|s| s.daemons.get(role).and_then(|d| f(d).map(|v| (s.t_s, v))))
            .collect()
    };
    let rss_kb = fit(&series(&|d| Some(d.proc.rss_kb as f64)));
    let mut p99_ns = BTreeMap::new();
    let mut max_ns = BTreeMap::new();
    // Skip the first window: it holds the start-up (page faults of the first touches).
    let steady: Vec<&LatencyWindow> = windows.iter().skip(1).collect();
    for phase in phases_of(role) {
        let pts = |f: &dyn Fn(&Percentiles) -> u64| -> Vec<(f64, f64)> {
            steady
                .iter()
                .filter_map(|w| {
                    w.phases
                        .get(*phase)
                        .filter(|p| p.count > 0)
                        .map(|p| ((w.start_s + w.end_s) / 2.0, f(p) as f64))
                })
                .collect()
        };
        if let Some(f) = fit(&pts(&|p| p.p99)) {
            p99_ns.insert(phase.to_string(), f);
        }
        if let Some(f) = fit(&pts(&|p| p.max)) {
            max_ns.insert(phase.to_string(), f);
        }
    }
    Trend {
        rss_bytes_per_tick: rss_kb
            .filter(|_| ticks_per_s > 0.0)
            .map(|f| f.per_min * 1024.0 / (60.0 * ticks_per_s)),
        rss_kb,
        recording_bytes_per_tick: None,
        fds: fit(&series(&|d| Some(d.proc.fds as f64))),
        threads: fit(&series(&|d| Some(d.proc.threads as f64))),
        cpu_pct: fit(&series(&|d| d.cpu_pct)),
        p99_ns,
        max_ns,
    }
}

fn run_args(args: &SoakArgs, out: PathBuf) -> RunArgs {
    RunArgs {
        choice: args.choice.clone(),
        duration: Some(args.duration),
        period: args.period,
        out: Some(out),
        wait: args.wait,
        loop_name: args.loop_name.clone(),
        no_plots: args.no_plots,
        ..Default::default()
    }
}

fn command_line(args: &SoakArgs) -> String {
    let mut c = format!(
        "fuzzloop soak --duration {}",
        format_duration(args.duration)
    );
    if let Some(n) = args.choice.example {
        c += &format!(" --example {n}");
    }
    if let Some(f) = &args.choice.config {
        c += &format!(" --config {}", f.display());
    }
    if let Some(p) = args.period {
        c += &format!(" --period {}", format_duration(p));
    }
    if args.every != Duration::from_secs(10) {
        c += &format!(" --every {}", format_duration(args.every));
    }
    if let Some(w) = args.wait {
        c += &format!(" --wait {}", fuzzloop_rt::config::WaitStrategy::from(w));
    }
    c
}

/// Samples both daemons every `every` until `done` says the run is over. No sample is taken
/// after `until` (since the start): the daemons' teardown (ports dropped, helper threads joined)
/// must not read as a trend.
fn sample_loop(
    every: Duration,
    until: Duration,
    done: &dyn Fn() -> bool,
    console: &Console,
) -> Vec<SoakSample> {
    let t0 = Instant::now();
    let mut samples: Vec<SoakSample> = Vec::new();
    let mut prev: BTreeMap<String, (u32, f64, f64)> = BTreeMap::new();
    let mut next = t0 + every;
    while !done() {
        std::thread::sleep(Duration::from_millis(50));
        if Instant::now() < next {
            continue;
        }
        next += every;
        let t_s = t0.elapsed().as_secs_f64();
        if t_s > until.as_secs_f64() {
            continue;
        }
        let mut daemons = BTreeMap::new();
        for (role, comm) in DAEMONS {
            let Some(&pid) = own_children_named(comm).first() else {
                continue;
            };
            let Some(p) = sample_proc(pid) else {
                continue;
            };
            let cpu_pct = prev
                .get(role)
                .filter(|(ppid, _, _)| *ppid == pid)
                .map(|(_, pt, pc)| 100.0 * (p.cpu_s - pc) / (t_s - pt).max(1e-9));
            prev.insert(role.to_string(), (pid, t_s, p.cpu_s));
            daemons.insert(
                role.to_string(),
                DaemonSample {
                    pid,
                    proc: p,
                    cpu_pct,
                },
            );
        }
        let line = daemons
            .iter()
            .map(|(r, d)| {
                format!(
                    "{r} RSS {} kB, {} fds, CPU {}",
                    d.proc.rss_kb,
                    d.proc.fds,
                    d.cpu_pct.map_or("-".into(), |c| format!("{c:.0} %"))
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        console.line(&format!("soak: t {t_s:>7.1} s  {line}"));
        samples.push(SoakSample { t_s, daemons });
    }
    samples
}

/// A value as the summary prints it: whole numbers without decimals, others with one.
fn short(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v}")
    } else {
        format!("{v:.1}")
    }
}

fn fmt_fit(f: Option<&Fit>, unit: &str) -> String {
    match f {
        Some(f) => format!(
            "{:>12.1} {unit}/min  (first {}, last {}, {} points)",
            f.per_min,
            short(f.first),
            short(f.last),
            f.points
        ),
        None => "(too few points)".into(),
    }
}

/// Writes the human summary of a soak.
pub fn write_summary<W: Write>(w: &mut W, r: &SoakReport) -> std::io::Result<()> {
    writeln!(
        w,
        "soak: {}, T = {} s, {} s, sampled every {} s ({} samples)",
        r.config,
        r.period_s,
        r.duration_s,
        r.every_s,
        r.samples.len()
    )?;
    for (role, t) in &r.trend {
        writeln!(w, "{role}:")?;
        writeln!(w, "  RSS        {}", fmt_fit(t.rss_kb.as_ref(), "kB"))?;
        if let Some(b) = t.rss_bytes_per_tick {
            match t.recording_bytes_per_tick {
                Some(rec) => writeln!(
                    w,
                    "             = {b:.1} bytes per tick (the recording, {rec} B per tick, was pre-faulted at start)"
                )?,
                None => writeln!(w, "             = {b:.1} bytes per tick")?,
            }
        }
        writeln!(w, "  open fds   {}", fmt_fit(t.fds.as_ref(), "fds"))?;
        writeln!(w, "  threads    {}", fmt_fit(t.threads.as_ref(), ""))?;
        writeln!(w, "  CPU        {}", fmt_fit(t.cpu_pct.as_ref(), "%"))?;
        for (phase, f) in &t.p99_ns {
            writeln!(w, "  p99 {phase:<14} {}", fmt_fit(Some(f), "ns"))?;
        }
        for (phase, f) in &t.max_ns {
            writeln!(w, "  max {phase:<14} {}", fmt_fit(Some(f), "ns"))?;
        }
    }
    for k in [
        "ticks_run",
        "late_commands",
        "overruns",
        "bounded",
        "aborted",
    ] {
        writeln!(w, "{k}: {}", r.run[k])?;
    }
    Ok(())
}

/// `recording_bytes_per_tick` of `<dir>/<role>.json` (read with the daemon's own type), if the
/// daemon wrote it.
fn recording_bytes_per_tick(dir: &Path, role: &str) -> Option<u64> {
    use fuzzloop_node::files::{self, ControllerSummary, PlantSummary};
    let path = dir.join(format!("{role}.json"));
    match role {
        "plant" => files::read(&path)
            .ok()
            .map(|s: PlantSummary| s.recording_bytes_per_tick),
        _ => files::read(&path)
            .ok()
            .map(|s: ControllerSummary| s.recording_bytes_per_tick),
    }
}

/// `fuzzloop soak`: plans the run as `fuzzloop run` would (a bad config is refused before
/// anything starts), runs it while sampling, and writes `soak.json`. The caller prints
/// `wrote <dir>` last.
pub fn soak<W: Write>(args: &SoakArgs, out: &mut W) -> Result<SoakOutcome, ToolError> {
    if args.every.is_zero() {
        return Err(ToolError::Usage("--every must be positive".into()));
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| fuzzloop_rt::out_dir::default_out_dir("soak"));
    let plan = run::plan(&run_args(args, dir.clone()))?;
    crate::runner::out::prepare_out(&dir, args.force)?;
    let bins = DaemonBins::of_this_build()?;
    let stop = fuzzloop_rt::shutdown::Shutdown::install()
        .map_err(|e| ToolError::Daemon(format!("cannot install the signal handlers: {e}")))?;
    let console = Console::stderr();
    let finished = std::sync::atomic::AtomicBool::new(false);
    let (outcome, samples): (Result<RunOutcome, ToolError>, Vec<SoakSample>) =
        std::thread::scope(|s| {
            let worker = s.spawn(|| {
                let r = run::execute(&plan, &bins, &stop, &console);
                finished.store(true, std::sync::atomic::Ordering::Release);
                r
            });
            // The run ends at least `duration` after the start; the last half interval is left
            // out.
            let until = args.duration.saturating_sub(args.every / 2);
            let samples = sample_loop(
                args.every,
                until,
                &|| finished.load(std::sync::atomic::Ordering::Acquire),
                &console,
            );
            let outcome = worker
                .join()
                .unwrap_or_else(|_| Err(ToolError::Daemon("the run's thread panicked".into())));
            (outcome, samples)
        });
    let outcome = outcome?;
    let every_s = args.every.as_secs_f64();
    let windows = latency_windows(&outcome.dir, every_s);
    let ticks_per_s = 1.0 / plan.settings.period_s();
    let trend = DAEMONS
        .iter()
        .map(|(role, _)| {
            let mut t = self::trend(role, &samples, &windows, ticks_per_s);
            t.recording_bytes_per_tick = recording_bytes_per_tick(&outcome.dir, role);
            (role.to_string(), t)
        })
        .collect();
    let rep = serde_json::to_value(&outcome.report).unwrap_or_default();
    let pick = [
        "ticks",
        "ticks_run",
        "late_commands",
        "overruns",
        "bounded",
        "aborted",
        "faults",
        "latency_ns",
        "outputs",
    ];
    let run = serde_json::Value::Object(
        pick.iter()
            .filter_map(|k| rep.get(*k).map(|v| (k.to_string(), v.clone())))
            .collect(),
    );
    let report = SoakReport {
        schema_version: SCHEMA_VERSION,
        command: command_line(args),
        config: plan.cfg.source.label(),
        period_s: plan.settings.period_s(),
        duration_s: plan.settings.duration.as_secs_f64(),
        every_s,
        wait: plan.wait.to_string(),
        samples,
        latency_windows: windows,
        trend,
        run,
    };
    let path = outcome.dir.join("soak.json");
    let json =
        serde_json::to_string_pretty(&report).map_err(|e| ToolError::Daemon(e.to_string()))?;
    std::fs::write(&path, json + "\n").map_err(|e| ToolError::io(&path, e))?;
    write_summary(out, &report).map_err(|e| ToolError::io(&outcome.dir, e))?;
    Ok(SoakOutcome {
        dir: outcome.dir,
        aborted: outcome.report.aborted.is_some(),
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_line_per_minute() {
        let pts: Vec<(f64, f64)> = (0..7)
            .map(|i| (10.0 * i as f64, 100.0 + 3.0 * i as f64))
            .collect();
        let f = fit(&pts).unwrap();
        // 3 per 10 s = 18 per minute.
        assert!((f.per_min - 18.0).abs() < 1e-9, "{f:?}");
        assert_eq!((f.first, f.last, f.points), (100.0, 118.0, 7));
        assert!(fit(&pts[..1]).is_none());
        assert!(fit(&[(5.0, 1.0), (5.0, 2.0)]).is_none());
        let flat: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 12.0)).collect();
        assert_eq!(fit(&flat).unwrap().per_min, 0.0);
    }

    #[test]
    fn samples_this_process_from_proc() {
        let me = sample_proc(std::process::id()).expect("our own /proc entry");
        assert!(me.rss_kb > 0 && me.fds >= 3 && me.threads >= 1, "{me:?}");
        assert!(me.cpu_s >= 0.0);
        assert!(sample_proc(u32::MAX).is_none());
    }

    #[test]
    fn trends_convert_rss_to_bytes_per_tick() {
        let samples: Vec<SoakSample> = (0..4)
            .map(|i| SoakSample {
                t_s: 60.0 * i as f64,
                daemons: [(
                    "plant".to_string(),
                    DaemonSample {
                        pid: 1,
                        proc: ProcSample {
                            rss_kb: 1000 + 600 * i,
                            fds: 9,
                            threads: 3,
                            cpu_s: 0.0,
                        },
                        cpu_pct: None,
                    },
                )]
                .into(),
            })
            .collect();
        let t = trend("plant", &samples, &[], 1000.0);
        assert!((t.rss_kb.unwrap().per_min - 600.0).abs() < 1e-9);
        // 600 kB/min at 60 000 ticks/min = 10.24 bytes per tick.
        assert!((t.rss_bytes_per_tick.unwrap() - 10.24).abs() < 1e-9);
        assert_eq!(t.fds.unwrap().per_min, 0.0);
        assert!(t.cpu_pct.is_none());
        assert!(trend("controller", &samples, &[], 1000.0).rss_kb.is_none());
    }
}
