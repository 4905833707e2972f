//! `fuzzloop run`'s process supervision: start the two daemons as direct child processes, read
//! their output, forward SIGINT/SIGTERM, enforce the end of the run, and record how each ended.
//!
//! - **Start.** Each daemon is a `std::process::Command` on the binary (no shell), with stdin
//!   closed and stdout and stderr piped. Before `exec`, the child asks the kernel for
//!   `PR_SET_PDEATHSIG(SIGTERM)`, so that a `run` that is itself killed does not leave its daemons
//!   spinning on their cores.
//! - **Output.** One reader thread per pipe. A stdout line `status {json}` updates the daemon's
//!   latest [`StatusLine`] (the live line); every other line, stdout or stderr, is appended to
//!   `DIR/<role>.log` and echoed to `run`'s stderr prefixed with the daemon's name
//!   (`[plant] ...`).
//! - **Signals.** `run` installs `fuzzloop_rt::shutdown`'s SIGINT/SIGTERM flag and polls it; when
//!   it is set, every child still running gets SIGTERM (the daemons stop cleanly on it and write
//!   their files).
//! - **The end.** Children are reaped with `wait4(WNOHANG)`, which also gives their CPU time, so
//!   that a killed daemon's CPU is known too. When one dies, the other keeps running: it ends on
//!   its own (the plant after N ticks, the controller on the LAST sample or when the plant is
//!   gone) or, at the latest, at the run's deadline — the planned duration plus a grace period
//!   after the plant's tick 0 — when it gets SIGTERM, and SIGKILL [`kill_after`] later. In
//!   lockstep there is no clock: the deadline moves on while the plant's status shows progress.
//!   With an external plant (not a child), the controller's status lines stand in for the
//!   plant's, and [`SuperviseOptions::startup`] allows for a plant started by hand.
//!
//! All of this runs in the parent, off the daemons' hot paths; it may allocate and lock freely.

use crate::runner::report::CpuTimes;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the daemons may take to start and shake hands before the run's clock is assumed to
/// have started.
pub const STARTUP_ALLOWANCE: Duration = Duration::from_secs(10);

/// How long a child that got SIGTERM has to end before it gets SIGKILL: 5 s, plus 5 µs per tick
/// of the run, since a daemon stopped by SIGTERM still writes all its rows (a 10-minute run at
/// 10 kHz writes 6 million).
pub fn kill_after(ticks: u64) -> Duration {
    Duration::from_secs(5)
        + Duration::from_micros(5).saturating_mul(ticks.min(u32::MAX as u64) as u32)
}

/// In lockstep, the deadline moves on while the plant's tick advanced within this long.
pub const LOCKSTEP_PROGRESS_WINDOW: Duration = Duration::from_secs(3);

/// How often the parent polls its children and redraws the live line.
const POLL: Duration = Duration::from_millis(20);

/// The grace period after the planned end: 5 s plus a tenth of the duration.
pub fn grace(duration: Duration) -> Duration {
    Duration::from_secs(5) + duration / 10
}

/// One `status {json}` line of a daemon (the format of `fuzzloop_rt::status`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StatusLine {
    /// The latest tick index.
    pub tick: u64,
    /// Its plant time in seconds.
    pub t_s: f64,
    /// The p99 of each phase so far.
    #[serde(default)]
    pub p99_ns: BTreeMap<String, u64>,
    /// Late commands so far.
    #[serde(default)]
    pub late_commands: u64,
    /// Overruns so far.
    #[serde(default)]
    pub overruns: u64,
}

/// Parses a stdout line `status {json}`; `None` for any other line (or bad JSON).
pub fn parse_status_line(line: &str) -> Option<StatusLine> {
    serde_json::from_str(line.trim_end().strip_prefix("status ")?).ok()
}

/// A daemon to start: its role (`plant`, `controller`), its binary and its arguments.
#[derive(Debug, Clone)]
pub struct DaemonSpec {
    /// `plant` or `controller` (the prefix of its files: `plant.csv`, `plant.log`).
    pub role: &'static str,
    /// The binary.
    pub program: PathBuf,
    /// The command-line arguments.
    pub args: Vec<OsString>,
}

impl DaemonSpec {
    /// The binary's file name (`plant-daemon`).
    pub fn name(&self) -> String {
        self.program
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("{}-daemon", self.role))
    }
}

/// How a child process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    /// It exited with this code.
    Exited(i32),
    /// A signal killed it.
    Signalled(i32),
}

impl ExitKind {
    /// `exit status 3`, `killed by signal 9 (SIGKILL)`.
    pub fn describe(&self) -> String {
        match *self {
            ExitKind::Exited(c) => format!("exit status {c}"),
            ExitKind::Signalled(s) => format!("killed by signal {s} ({})", signal_name(s)),
        }
    }

    /// The exit code, if it exited.
    pub fn code(&self) -> Option<i32> {
        match *self {
            ExitKind::Exited(c) => Some(c),
            ExitKind::Signalled(_) => None,
        }
    }
}

pub use fuzzloop_rt::shutdown::signal_name;

/// How one daemon ended, as the parent saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildEnd {
    /// `plant` or `controller`.
    pub role: &'static str,
    /// The binary's name (`plant-daemon`).
    pub name: String,
    /// Its process id.
    pub pid: u32,
    /// How it ended.
    pub exit: ExitKind,
    /// The CPU time `wait4` reported for it.
    pub cpu: CpuTimes,
    /// From spawn to reaping, in seconds.
    pub lifetime_s: f64,
    /// The first signal the parent sent it (forwarded SIGINT/SIGTERM, or the deadline's).
    pub signalled_by_us: Option<i32>,
    /// Whether it was still running at the run's deadline.
    pub timed_out: bool,
    /// Whether it did not stop within `kill_after` of SIGTERM and got SIGKILL: it was stuck.
    pub killed: bool,
    /// Its latest status line.
    pub last_status: Option<StatusLine>,
    /// Its last non-empty stderr line.
    pub last_stderr: Option<String>,
    /// The plant time (from the plant's latest status line) when it was reaped.
    pub reaped_at_t_s: Option<f64>,
}

impl ChildEnd {
    /// Whether it died, rather than ended: killed by a signal the parent did not send, or exited
    /// with a code other than 0 (done) and 3 (stopped early on its own, with its files written).
    pub fn died(&self) -> bool {
        match self.exit {
            ExitKind::Signalled(_) => self.signalled_by_us.is_none(),
            ExitKind::Exited(c) => c != 0 && c != 3,
        }
    }
}

/// What supervision saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Supervision {
    /// Each daemon's end, in start order (controller, then plant).
    pub ends: Vec<ChildEnd>,
    /// The role of the first daemon that [died](ChildEnd::died), in the order they were reaped.
    pub first_death: Option<&'static str>,
    /// The SIGINT/SIGTERM `run` itself received, if any.
    pub interrupted: Option<i32>,
    /// Wall time from the first spawn until both were reaped, in seconds.
    pub wall_s: f64,
}

impl Supervision {
    /// The end of the daemon with this role.
    pub fn end(&self, role: &str) -> Option<&ChildEnd> {
        self.ends.iter().find(|e| e.role == role)
    }
}

/// `run`'s stderr: lines from the daemons, and a live progress line kept at the bottom.
///
/// On a terminal the live line is redrawn in place (`\r`, erase line) and a daemon's line is
/// printed above it. Elsewhere (a pipe, a file, a test) the live line is printed as a line of
/// its own, at most every `plain_every`.
#[derive(Debug, Clone)]
pub struct Console {
    inner: Arc<Mutex<ConsoleState>>,
}

#[derive(Debug)]
struct ConsoleState {
    tty: bool,
    live: Option<String>,
    last_plain: Option<Instant>,
    /// The live line last printed as a plain line (not on a terminal).
    printed: Option<String>,
    plain_every: Duration,
    /// Prints nothing (`sweep --real`: its own progress line instead).
    quiet: bool,
}

impl Console {
    /// A console that prints nothing: the daemons' lines stay in their logs.
    pub fn quiet() -> Self {
        let c = Console::new(false, Duration::from_secs(3600));
        c.lock().quiet = true;
        c
    }

    /// A console on stderr (a terminal or not, as it is).
    pub fn stderr() -> Self {
        Console::new(std::io::stderr().is_terminal(), Duration::from_secs(5))
    }

    /// A console that treats stderr as a terminal or not.
    pub fn new(tty: bool, plain_every: Duration) -> Self {
        Console {
            inner: Arc::new(Mutex::new(ConsoleState {
                tty,
                live: None,
                last_plain: None,
                printed: None,
                plain_every,
                quiet: false,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, ConsoleState> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Prints a line above the live line.
    pub fn line(&self, text: &str) {
        let st = self.lock();
        if st.quiet {
            return;
        }
        let mut err = std::io::stderr().lock();
        if st.tty && st.live.is_some() {
            // The live line redrawn as `live` draws it, cut to the terminal's width: an uncut
            // one would wrap, and the next `\r\x1b[2K` would erase only its last row, leaving a
            // stale copy above every message.
            let shown = fit(st.live.as_deref().unwrap_or(""), terminal_width());
            let _ = write!(err, "\r\x1b[2K{text}\n{shown}");
        } else {
            let _ = writeln!(err, "{text}");
        }
        let _ = err.flush();
    }

    /// Replaces the live line.
    pub fn live(&self, text: String) {
        let mut st = self.lock();
        if st.quiet {
            return;
        }
        let mut err = std::io::stderr().lock();
        if st.tty {
            // A line wider than the terminal would wrap, and `\r` would redraw only its last row.
            let shown = fit(&text, terminal_width());
            let _ = write!(err, "\r\x1b[2K{shown}");
        } else if st.last_plain.is_none_or(|t| t.elapsed() >= st.plain_every) {
            st.last_plain = Some(Instant::now());
            st.printed = Some(text.clone());
            let _ = writeln!(err, "{text}");
        }
        let _ = err.flush();
        st.live = Some(text);
    }

    /// Ends the live line: on a terminal it stays on screen as it is; elsewhere its last state is
    /// printed unless it already was.
    pub fn finish(&self) {
        let mut st = self.lock();
        if st.quiet {
            return;
        }
        let mut err = std::io::stderr().lock();
        if st.tty && st.live.is_some() {
            let _ = writeln!(err);
        } else if !st.tty && st.live.is_some() && st.live != st.printed {
            let _ = writeln!(err, "{}", st.live.as_deref().unwrap_or(""));
        }
        let _ = err.flush();
        st.live = None;
        st.printed = None;
    }
}

/// The live line as drawn on a terminal `width` columns wide (unknown: uncut): at most
/// `width − 1` characters, so that it never wraps, nor leaves the cursor past the last column.
pub fn fit(text: &str, width: Option<usize>) -> String {
    let width = width.unwrap_or(usize::MAX).saturating_sub(1);
    text.chars().take(width).collect()
}

/// The width of the terminal on stderr, if it is one.
fn terminal_width() -> Option<usize> {
    // SAFETY: TIOCGWINSZ writes a winsize into the zeroed struct we pass; fd 2 is stderr.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::ioctl(libc::STDERR_FILENO, libc::TIOCGWINSZ, &mut ws) };
    (rc == 0 && ws.ws_col > 0).then_some(usize::from(ws.ws_col))
}

/// The latest status line of each daemon, shared with the reader threads.
#[derive(Debug, Default)]
struct Shared {
    status: BTreeMap<&'static str, (StatusLine, Instant)>,
    last_stderr: BTreeMap<&'static str, String>,
    /// When the plant's tick last advanced.
    plant_progress: Option<(u64, Instant)>,
    /// The plant's tick 0 on the parent's clock, estimated from its first status line.
    plant_tick0: Option<Instant>,
    /// Whose status lines give the run's clock: the plant's, or the controller's when the plant
    /// is not a child (an external plant).
    clock_role: &'static str,
}

/// Formats a latency for the live line: `850ns`, `14.2us`, `1.3ms`.
pub fn short_ns(ns: u64) -> String {
    if ns < 1_000 {
        format!("{ns}ns")
    } else if ns < 1_000_000 {
        format!("{:.1}us", ns as f64 / 1e3)
    } else if ns < 1_000_000_000 {
        format!("{:.1}ms", ns as f64 / 1e6)
    } else {
        format!("{:.1}s", ns as f64 / 1e9)
    }
}

/// The live line: plant time against the duration, a bar, the latest p99 of every phase, late
/// commands and overruns.
pub fn live_line(
    duration_s: f64,
    lockstep: bool,
    plant: Option<&StatusLine>,
    controller: Option<&StatusLine>,
) -> String {
    let t = plant.or(controller).map_or(0.0, |s| s.t_s);
    let frac = if duration_s > 0.0 {
        (t / duration_s).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let filled = (frac * 20.0).round() as usize;
    let mut s = format!(
        "{} t {:>6.1} / {:.1} s [{}{}] {:>3.0}%  p99:",
        if lockstep { "lockstep" } else { "run" },
        t,
        duration_s,
        "#".repeat(filled),
        "-".repeat(20 - filled),
        100.0 * frac
    );
    let mut any = false;
    for (phase, label) in [
        ("wake", "wake"),
        ("y_oneway", "y"),
        ("compute", "compute"),
        ("v_oneway", "v"),
        ("control_delay", "delay"),
    ] {
        let v = plant
            .and_then(|p| p.p99_ns.get(phase))
            .or_else(|| controller.and_then(|c| c.p99_ns.get(phase)));
        if let Some(v) = v {
            s += &format!(" {label} {}", short_ns(*v));
            any = true;
        }
    }
    if !any {
        s += " -";
    }
    if let Some(p) = plant {
        s += &format!("  late {}  overruns {}", p.late_commands, p.overruns);
    }
    s
}

fn reader_thread<R: Read + Send + 'static>(
    pipe: R,
    role: &'static str,
    name: String,
    is_stdout: bool,
    log: Arc<Mutex<Option<std::fs::File>>>,
    shared: Arc<Mutex<Shared>>,
    console: Console,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name(format!("{role}-{}", if is_stdout { "out" } else { "err" }))
        .spawn(move || {
            let reader = BufReader::new(pipe);
            for line in reader.split(b'\n') {
                let Ok(bytes) = line else { break };
                let line = String::from_utf8_lossy(&bytes).into_owned();
                if is_stdout && let Some(st) = parse_status_line(&line) {
                    let now = Instant::now();
                    let mut sh = shared.lock().unwrap_or_else(|p| p.into_inner());
                    if role == sh.clock_role {
                        if sh.plant_progress.is_none_or(|(k, _)| st.tick > k) {
                            sh.plant_progress = Some((st.tick, now));
                        }
                        if sh.plant_tick0.is_none() {
                            sh.plant_tick0 =
                                now.checked_sub(Duration::from_secs_f64(st.t_s.clamp(0.0, 1e6)));
                        }
                    }
                    sh.status.insert(role, (st, now));
                    continue;
                }
                if let Some(f) = log.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
                    let _ = writeln!(f, "{line}");
                }
                if !is_stdout && !line.trim().is_empty() {
                    shared
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .last_stderr
                        .insert(role, line.trim().to_string());
                }
                // stdout's `wrote <dir>` is the daemon's own last line; `run` prints its own.
                if !(is_stdout && line.starts_with("wrote ")) {
                    console.line(&format!("[{}] {line}", name_prefix(&name)));
                }
            }
        })
}

/// `plant` for `plant-daemon`.
fn name_prefix(name: &str) -> &str {
    name.strip_suffix("-daemon").unwrap_or(name)
}

struct Running {
    spec: DaemonSpec,
    pid: u32,
    started: Instant,
    signalled: Option<i32>,
    term_at: Option<Instant>,
    killed: bool,
    timed_out: bool,
    end: Option<ChildEnd>,
    _child: std::process::Child,
}

fn send_signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) with a pid of a child that has not been reaped yet (so the pid cannot have
    // been reused) and a valid signal number.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// `wait4(pid, WNOHANG)`: the exit and CPU time of `pid` if it has ended.
fn try_reap(pid: u32) -> Option<(ExitKind, CpuTimes)> {
    let mut status: libc::c_int = 0;
    // SAFETY: a zeroed rusage is a valid out-value; pid is our own unreaped child.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::wait4(pid as libc::pid_t, &mut status, libc::WNOHANG, &mut ru) };
    if rc != pid as libc::pid_t {
        return None;
    }
    let exit = if libc::WIFSIGNALED(status) {
        ExitKind::Signalled(libc::WTERMSIG(status))
    } else {
        ExitKind::Exited(libc::WEXITSTATUS(status))
    };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Some((
        exit,
        CpuTimes {
            user: tv(ru.ru_utime),
            system: tv(ru.ru_stime),
        },
    ))
}

/// Why the daemons could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start {program}: {source}")]
pub struct SpawnError {
    /// The binary.
    pub program: String,
    /// The OS error.
    pub source: std::io::Error,
}

/// The settings of one supervision.
#[derive(Debug, Clone)]
pub struct SuperviseOptions {
    /// Where the `<role>.log` files go.
    pub dir: PathBuf,
    /// The planned duration.
    pub duration: Duration,
    /// Lockstep: no clock, the deadline follows progress.
    pub lockstep: bool,
    /// How long after SIGTERM a child gets SIGKILL ([`kill_after`]).
    pub kill_after: Duration,
    /// How long the daemons may take to start and shake hands ([`STARTUP_ALLOWANCE`]; longer
    /// for an external plant, which a user may start by hand).
    pub startup: Duration,
}

/// Starts the daemons in order; should one fail to start, the ones started get SIGTERM and
/// are waited for (SIGKILL after [`kill_after`]), and the error is returned.
fn spawn_all(
    specs: &[DaemonSpec],
    opts: &SuperviseOptions,
    shared: &Arc<Mutex<Shared>>,
    console: &Console,
) -> Result<(Vec<Running>, Vec<std::thread::JoinHandle<()>>), SpawnError> {
    let mut running: Vec<Running> = Vec::new();
    let mut readers = Vec::new();
    for spec in specs {
        match spawn_one(spec, opts, shared, console) {
            Ok((r, mut threads)) => {
                console.line(&format!(
                    "fuzzloop: started {} (pid {})",
                    spec.name(),
                    r.pid
                ));
                running.push(r);
                readers.append(&mut threads);
            }
            Err(e) => {
                for r in &mut running {
                    send_signal(r.pid, libc::SIGTERM);
                }
                for r in &running {
                    // Bounded: SIGKILL after kill_after (nothing has run yet).
                    let t = Instant::now();
                    while try_reap(r.pid).is_none() {
                        if t.elapsed() > kill_after(0) {
                            send_signal(r.pid, libc::SIGKILL);
                        }
                        std::thread::sleep(POLL);
                    }
                }
                return Err(e);
            }
        }
    }

    Ok((running, readers))
}

/// Reaps the daemons that have ended, each with its last status and stderr line; the first
/// that died is noted in `first_death`.
fn reap(
    running: &mut [Running],
    shared: &Arc<Mutex<Shared>>,
    console: &Console,
    first_death: &mut Option<&'static str>,
) {
    for r in running.iter_mut().filter(|r| r.end.is_none()) {
        if let Some((exit, cpu)) = try_reap(r.pid) {
            let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
            let end = ChildEnd {
                role: r.spec.role,
                name: r.spec.name(),
                pid: r.pid,
                exit,
                cpu,
                lifetime_s: r.started.elapsed().as_secs_f64(),
                signalled_by_us: r.signalled,
                timed_out: r.timed_out,
                killed: r.killed,
                last_status: sh.status.get(r.spec.role).map(|(s, _)| s.clone()),
                last_stderr: sh.last_stderr.get(r.spec.role).cloned(),
                reaped_at_t_s: sh.status.get("plant").map(|(s, _)| s.t_s),
            };
            drop(sh);
            if end.died() && first_death.is_none() {
                *first_death = Some(r.spec.role);
            }
            let msg = format!(
                "fuzzloop: {} (pid {}) ended: {}{}",
                end.name,
                end.pid,
                exit.describe(),
                if end.died() { " — it died" } else { "" }
            );
            console.line(&msg);
            r.end = Some(end);
        }
    }
}

/// The run's deadline (the planned end plus grace from the plant's tick 0, or from the start in
/// lockstep, pushed on by the plant's progress there): SIGTERM past it, SIGKILL `kill_after`
/// after a SIGTERM.
fn enforce_deadline(
    running: &mut [Running],
    opts: &SuperviseOptions,
    t0: Instant,
    shared: &Arc<Mutex<Shared>>,
    first_death: Option<&'static str>,
    console: &Console,
) {
    let now = Instant::now();
    let deadline = {
        let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
        let base = if opts.lockstep {
            t0 + opts.startup
        } else {
            sh.plant_tick0.unwrap_or(t0 + opts.startup)
        };
        let mut d = base + opts.duration + grace(opts.duration);
        if opts.lockstep
            && first_death.is_none()
            && let Some((_, at)) = sh.plant_progress
        {
            d = d.max(at + LOCKSTEP_PROGRESS_WINDOW);
        }
        d
    };
    for r in running.iter_mut().filter(|r| r.end.is_none()) {
        if now >= deadline && r.term_at.is_none() {
            console.line(&format!(
                "fuzzloop: {} is still running past the planned end plus grace: SIGTERM",
                r.spec.name()
            ));
            send_signal(r.pid, libc::SIGTERM);
            r.signalled.get_or_insert(libc::SIGTERM);
            r.term_at = Some(now);
            r.timed_out = true;
        }
        if let Some(t) = r.term_at
            && !r.killed
            && now.duration_since(t) >= opts.kill_after
        {
            console.line(&format!(
                "fuzzloop: {} did not stop {} s after SIGTERM: SIGKILL",
                r.spec.name(),
                opts.kill_after.as_secs()
            ));
            send_signal(r.pid, libc::SIGKILL);
            r.killed = true;
        }
    }
}

/// Starts the daemons in order, supervises them until both have ended (see the module docs),
/// and returns how they ended. `stop` is `run`'s own SIGINT/SIGTERM flag.
///
/// Should the second daemon fail to start, the first gets SIGTERM and is waited for, and the
/// error is returned.
pub fn supervise(
    specs: &[DaemonSpec],
    opts: &SuperviseOptions,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    console: &Console,
) -> Result<Supervision, SpawnError> {
    let shared = Arc::new(Mutex::new(Shared {
        clock_role: if specs.iter().any(|s| s.role == "plant") {
            "plant"
        } else {
            "controller"
        },
        ..Shared::default()
    }));
    let t0 = Instant::now();
    let (mut running, readers) = spawn_all(specs, opts, &shared, console)?;

    let duration_s = opts.duration.as_secs_f64();
    let mut interrupted = None;
    let mut first_death = None;
    let mut last_live = Instant::now() - Duration::from_secs(1);
    loop {
        reap(&mut running, &shared, console, &mut first_death);
        if running.iter().all(|r| r.end.is_some()) {
            break;
        }

        // Forward our SIGINT/SIGTERM.
        if stop.requested() && interrupted.is_none() {
            interrupted = Some(stop.signal().unwrap_or(libc::SIGTERM));
            console.line("fuzzloop: stopping the daemons (SIGTERM)");
            for r in running.iter_mut().filter(|r| r.end.is_none()) {
                send_signal(r.pid, libc::SIGTERM);
                r.signalled.get_or_insert(libc::SIGTERM);
                r.term_at.get_or_insert_with(Instant::now);
            }
        }

        enforce_deadline(&mut running, opts, t0, &shared, first_death, console);

        // The live line.
        if last_live.elapsed() >= Duration::from_millis(250) {
            last_live = Instant::now();
            let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
            let line = live_line(
                duration_s,
                opts.lockstep,
                sh.status.get("plant").map(|(s, _)| s),
                sh.status.get("controller").map(|(s, _)| s),
            );
            drop(sh);
            console.live(line);
        }
        std::thread::sleep(POLL);
    }
    // The pipes close when the children are gone; the readers end.
    for h in readers {
        let _ = h.join();
    }
    // A child may be reaped before its reader threads have read its last lines: take the final
    // status and stderr lines now that the pipes are drained.
    {
        let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
        for e in running.iter_mut().filter_map(|r| r.end.as_mut()) {
            if let Some((s, _)) = sh.status.get(e.role) {
                e.last_status = Some(s.clone());
            }
            if let Some(l) = sh.last_stderr.get(e.role) {
                e.last_stderr = Some(l.clone());
            }
        }
    }
    {
        let sh = shared.lock().unwrap_or_else(|p| p.into_inner());
        console.live(live_line(
            duration_s,
            opts.lockstep,
            sh.status.get("plant").map(|(s, _)| s),
            sh.status.get("controller").map(|(s, _)| s),
        ));
    }
    console.finish();
    Ok(Supervision {
        ends: running.into_iter().filter_map(|r| r.end).collect(),
        first_death,
        interrupted,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

type Started = (Running, Vec<JoinHandle<()>>);

fn spawn_one(
    spec: &DaemonSpec,
    opts: &SuperviseOptions,
    shared: &Arc<Mutex<Shared>>,
    console: &Console,
) -> Result<Started, SpawnError> {
    let err = |source| SpawnError {
        program: spec.program.display().to_string(),
        source,
    };
    let log_path = opts.dir.join(format!("{}.log", spec.role));
    let log = Arc::new(Mutex::new(std::fs::File::create(&log_path).ok()));
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    set_parent_death_signal(&mut cmd);
    let mut child = cmd.spawn().map_err(err)?;
    let pid = child.id();
    let mut threads = Vec::new();
    if let Some(out) = child.stdout.take() {
        threads.push(
            reader_thread(
                out,
                spec.role,
                spec.name(),
                true,
                log.clone(),
                shared.clone(),
                console.clone(),
            )
            .map_err(err)?,
        );
    }
    if let Some(e) = child.stderr.take() {
        threads.push(
            reader_thread(
                e,
                spec.role,
                spec.name(),
                false,
                log,
                shared.clone(),
                console.clone(),
            )
            .map_err(err)?,
        );
    }
    Ok((
        Running {
            spec: spec.clone(),
            pid,
            started: Instant::now(),
            signalled: None,
            term_at: None,
            killed: false,
            timed_out: false,
            end: None,
            _child: child,
        },
        threads,
    ))
}

fn set_parent_death_signal(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the child between fork and exec and only calls prctl(2), which
    // is async-signal-safe; it allocates nothing and touches no lock.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// The binary `name` of this build: next to the running executable, or one directory up (a test
/// executable runs from `target/<profile>/deps/`).
pub fn sibling_binary(name: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate fuzzloop itself: {e}"))?;
    let file = format!("{name}{}", std::env::consts::EXE_SUFFIX);
    let dir = exe.parent().unwrap_or(Path::new("."));
    let candidates: Vec<PathBuf> = std::iter::once(dir.join(&file))
        .chain(dir.parent().map(|p| p.join(&file)))
        .collect();
    candidates.iter().find(|p| p.is_file()).cloned().ok_or_else(|| {
        format!(
            "{name} not found (looked for {}); build it with `cargo build -p fuzzloop-plant -p fuzzloop-controller`",
            candidates
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" and ")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_live_line_fits_the_terminal() {
        let line = "run t   20.0 / 20.0 s [####################] 100%  p99: wake 16.6µs";
        assert_eq!(fit(line, Some(11)), "run t   20");
        assert_eq!(fit(line, None), line);
        assert_eq!(fit(line, Some(200)), line);
        assert_eq!(fit(line, Some(0)), "");
        // Characters, not bytes: µ is one column.
        assert_eq!(fit("wake 16.6µs", Some(11)).chars().count(), 10);
    }

    #[test]
    fn parses_status_lines_and_nothing_else() {
        let s = parse_status_line(
            r#"status {"tick": 4999, "t_s": 5.000, "p99_ns": {"wake": 1830, "control_delay": 14203}, "late_commands": 2, "overruns": 1}"#,
        )
        .unwrap();
        assert_eq!(
            (s.tick, s.t_s, s.late_commands, s.overruns),
            (4999, 5.0, 2, 1)
        );
        assert_eq!(s.p99_ns["control_delay"], 14203);
        assert!(parse_status_line("wrote runs/x").is_none());
        assert!(parse_status_line("status {broken").is_none());
        assert!(parse_status_line("statusline {}").is_none());
    }

    #[test]
    fn the_live_line_shows_progress_and_p99() {
        let plant = parse_status_line(
            r#"status {"tick": 9999, "t_s": 10.0, "p99_ns": {"wake": 850, "v_oneway": 2100, "control_delay": 14203}, "late_commands": 0, "overruns": 3}"#,
        );
        let ctl = parse_status_line(
            r#"status {"tick": 9999, "t_s": 10.0, "p99_ns": {"y_oneway": 3000, "compute": 4100}, "late_commands": 0, "overruns": 0}"#,
        );
        let l = live_line(20.0, false, plant.as_ref(), ctl.as_ref());
        assert!(l.contains("10.0 / 20.0 s"), "{l}");
        assert!(l.contains("[##########----------]  50%"), "{l}");
        for part in [
            "wake 850ns",
            "y 3.0us",
            "compute 4.1us",
            "v 2.1us",
            "delay 14.2us",
            "overruns 3",
        ] {
            assert!(l.contains(part), "{part} missing: {l}");
        }
        assert!(live_line(20.0, true, None, None).ends_with("p99: -"));
    }

    #[test]
    fn deaths_are_told_from_ends() {
        let mut e = ChildEnd {
            role: "plant",
            name: "plant-daemon".into(),
            pid: 1,
            exit: ExitKind::Signalled(libc::SIGKILL),
            cpu: CpuTimes::default(),
            lifetime_s: 1.0,
            signalled_by_us: None,
            timed_out: false,
            killed: false,
            last_status: None,
            last_stderr: None,
            reaped_at_t_s: None,
        };
        assert!(e.died());
        assert_eq!(e.exit.describe(), "killed by signal 9 (SIGKILL)");
        e.signalled_by_us = Some(libc::SIGTERM);
        assert!(!e.died(), "a signal we sent is a stop, not a death");
        e.exit = ExitKind::Exited(3);
        assert!(!e.died(), "3: stopped early on its own, files written");
        e.exit = ExitKind::Exited(1);
        assert!(e.died());
        e.exit = ExitKind::Exited(0);
        assert!(!e.died());
    }

    #[test]
    fn supervises_real_children_and_sees_a_death() {
        // Two stand-ins for the daemons: one prints a status line and ends, one is killed.
        let dir = std::env::temp_dir().join(format!("fuzzloop-supervise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sh = |role: &'static str, script: &str| DaemonSpec {
            role,
            program: PathBuf::from("/bin/sh"),
            args: vec!["-c".into(), script.into()],
        };
        let specs = [
            sh(
                "controller",
                r#"echo 'status {"tick": 5, "t_s": 0.005, "p99_ns": {"compute": 4000}}'; echo hello >&2; exit 0"#,
            ),
            sh("plant", "kill -9 $$"),
        ];
        let opts = SuperviseOptions {
            dir: dir.clone(),
            duration: Duration::from_millis(10),
            lockstep: false,
            kill_after: kill_after(10),
            startup: STARTUP_ALLOWANCE,
        };
        let console = Console::new(false, Duration::from_secs(60));
        let s = supervise(
            &specs,
            &opts,
            &fuzzloop_rt::shutdown::Shutdown::manual(),
            &console,
        )
        .unwrap();
        assert_eq!(s.first_death, Some("plant"));
        let c = s.end("controller").unwrap();
        assert_eq!(c.exit, ExitKind::Exited(0));
        assert_eq!(c.last_status.as_ref().map(|s| s.tick), Some(5));
        assert_eq!(c.last_stderr.as_deref(), Some("hello"));
        let p = s.end("plant").unwrap();
        assert_eq!(p.exit, ExitKind::Signalled(libc::SIGKILL));
        let log = std::fs::read_to_string(dir.join("controller.log")).unwrap();
        assert_eq!(log, "hello\n", "status lines are not logged, stderr is");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
