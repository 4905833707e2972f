//! Real daemons for the fault, external-plant and handshake tests: the binaries built once per test process, an
//! isolated iceoryx2 world per test (its own loop name, prefix and root), daemons started as
//! child processes whose output is read live (status lines, stderr), killed with SIGKILL or
//! stopped with SIGTERM by their pid, and their files read back.
//!
//! The daemons pin cores 0 and 1, so every test that starts one holds [`CoreLock`] (the same
//! `$TMPDIR/fuzzloop-cores.lock` as `tests/tests/suite/controller_daemons.rs`), and runs alone.

pub use fuzzloop_faults::{AbortReason, Fault, FaultKind};
pub use fuzzloop_node::files::{self, ControllerSummary, Mode, PlantSummary};
use fuzzloop_tools::runner::supervise::{StatusLine, parse_status_line};
use fuzzloop_transport::iox::Iceoryx2Options;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The directory holding `plant-daemon`, `controller-daemon` and `fuzzloop` of this build
/// profile, brought up to date once per test process with a nested `cargo build` (a test run of
/// this package alone builds neither other packages' binaries nor a stale one).
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps/<test>")
            .to_path_buf();
        if let Some(cargo) = std::env::var_os("CARGO") {
            let mut cmd = Command::new(cargo);
            cmd.args([
                "build",
                "--quiet",
                "-p",
                "fuzzloop-plant",
                "-p",
                "fuzzloop-controller",
                "-p",
                "fuzzloop-tools",
                "--bins",
            ])
            .current_dir(env!("CARGO_MANIFEST_DIR"));
            if dir.file_name().is_some_and(|p| p == "release") {
                cmd.arg("--release");
            }
            let status = cmd.status().expect("run cargo build");
            assert!(status.success(), "cargo build of the binaries failed");
        }
        for b in ["plant-daemon", "controller-daemon", "fuzzloop"] {
            assert!(dir.join(b).exists(), "{} is missing", dir.join(b).display());
        }
        dir
    })
}

/// Holds the cross-process lock of the tests that pin cores.
pub struct CoreLock(#[allow(dead_code)] std::fs::File);

impl CoreLock {
    /// Blocks until the lock is ours.
    pub fn take() -> Self {
        use std::os::fd::AsRawFd;
        let path = std::env::temp_dir().join("fuzzloop-cores.lock");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .expect("open the core lock");
        // SAFETY: a valid open file descriptor; flock blocks until the lock is ours.
        let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
        assert_eq!(rc, 0, "flock {}", path.display());
        CoreLock(f)
    }
}

/// One test's isolated world: a loop name, an iceoryx2 prefix and root of its own, and a base
/// directory for outputs. Dropping it removes the root and the prefix's `/dev/shm` files, and
/// the base directory too unless the test is failing (its run directories are the evidence).
#[derive(Debug)]
pub struct World {
    /// The loop name (`--loop-name`).
    pub name: String,
    /// The iceoryx2 prefix (`FUZZLOOP_IOX_PREFIX`).
    pub prefix: String,
    /// The iceoryx2 root (`FUZZLOOP_IOX_ROOT`), short: event sockets live under it.
    pub root: PathBuf,
    /// Where the test's run directories go.
    pub base: PathBuf,
    /// The daemons' live flight records (`FUZZLOOP_FLIGHT_DIR`), a directory of its own in
    /// /dev/shm.
    pub flight: PathBuf,
    /// Whether dropping this world removes its files ([`with_loop_name`](Self::with_loop_name)'s
    /// copies share the original's and leave them to it).
    owns: bool,
}

impl World {
    /// A fresh world for test `test` (a short tag: it goes into file names).
    pub fn new(test: &str) -> Self {
        let tag = format!("{}-{test}", std::process::id());
        let base = std::env::temp_dir().join(format!("fuzzloop-world-{tag}"));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(&base).expect("create the base directory");
        // Short: a Unix socket path has at most 108 bytes.
        let root = std::env::temp_dir().join(format!("fzf-{tag}"));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("create the iceoryx2 root");
        let flight = PathBuf::from(format!("/dev/shm/fzfl-{tag}"));
        let _ = std::fs::remove_dir_all(&flight);
        std::fs::create_dir_all(&flight).expect("create the flight record directory");
        World {
            flight,
            name: format!("f{tag}"),
            prefix: format!("fzf_{}_{}_", std::process::id(), test.replace('-', "_")),
            root,
            base,
            owns: true,
        }
    }

    /// The same world with another loop name (same prefix and root).
    pub fn with_loop_name(&self, name: &str) -> World {
        World {
            name: name.to_string(),
            prefix: self.prefix.clone(),
            root: self.root.clone(),
            base: self.base.clone(),
            flight: self.flight.clone(),
            owns: false,
        }
    }

    /// `root` as iceoryx2 wants it, ending with `/`.
    pub fn root_arg(&self) -> String {
        format!("{}/", self.root.display())
    }

    /// The transport options of this world, for an in-process injector.
    pub fn options(&self) -> Iceoryx2Options {
        Iceoryx2Options {
            prefix: Some(self.prefix.clone()),
            root: Some(self.root_arg()),
            ..Iceoryx2Options::new(&self.name)
        }
    }

    /// A run directory `base/<name>`.
    pub fn out(&self, name: &str) -> PathBuf {
        self.base.join(name)
    }

    /// A command for binary `bin` in this world's iceoryx2 domain (no arguments yet).
    pub fn command(&self, bin: &str) -> Command {
        self.command_for(bin_dir().join(bin))
    }

    /// A command for any `program` (a Python interpreter, say) in this world's iceoryx2 domain.
    pub fn command_for(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("FUZZLOOP_IOX_PREFIX", &self.prefix)
            // `fuzzloop run` measures no stall floor before a test's run.
            .env(crate::run::ENV_NO_FLOOR, "1")
            .env("FUZZLOOP_IOX_ROOT", self.root_arg())
            .env("FUZZLOOP_FLIGHT_DIR", &self.flight)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// Starts daemon `bin` on this world's loop, writing into `out`, with `args`.
    pub fn daemon(&self, bin: &str, out: &Path, args: &[&str]) -> Daemon {
        let mut c = self.command(bin);
        c.args(args)
            .args(["--loop-name", &self.name, "--out"])
            .arg(out);
        Daemon::spawn(bin, c)
    }

    /// Files of this world left in /dev/shm (iceoryx2's per-prefix `global_mgmt` file aside),
    /// under its root, or among its flight records.
    pub fn leftovers(&self) -> Vec<String> {
        let mut left = Vec::new();
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with(&self.prefix) && !n.ends_with(".global_mgmt") {
                left.push(n);
            }
        }
        fn walk(p: &Path, left: &mut Vec<String>) {
            for e in std::fs::read_dir(p).into_iter().flatten().flatten() {
                if e.path().is_dir() {
                    walk(&e.path(), left);
                } else {
                    left.push(e.path().display().to_string());
                }
            }
        }
        walk(&self.root, &mut left);
        walk(&self.flight, &mut left);
        left
    }
}

impl Drop for World {
    fn drop(&mut self) {
        if !self.owns {
            return;
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.base);
        }
        let _ = std::fs::remove_dir_all(&self.root);
        let _ = std::fs::remove_dir_all(&self.flight);
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// What a daemon printed so far.
#[derive(Debug, Default)]
struct Output {
    stdout: Vec<String>,
    stderr: Vec<String>,
    status: Option<StatusLine>,
}

/// A running daemon (or `fuzzloop`) whose stdout and stderr are read live by two threads.
/// Dropping it kills a process still running (SIGKILL) and reaps it.
pub struct Daemon {
    /// The binary's name.
    pub name: String,
    child: Child,
    out: Arc<Mutex<Output>>,
    readers: Vec<std::thread::JoinHandle<()>>,
    exit: Option<ExitStatus>,
}

/// A finished daemon: its exit status and everything it printed.
#[derive(Debug)]
pub struct Done {
    /// The exit status.
    pub status: ExitStatus,
    /// stdout, status lines included.
    pub stdout: String,
    /// stderr.
    pub stderr: String,
}

impl Done {
    /// The exit code (`None` when a signal killed it).
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }
}

fn reader<R: Read + Send + 'static>(
    pipe: R,
    out: Arc<Mutex<Output>>,
    is_stdout: bool,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            let mut o = out.lock().unwrap_or_else(|p| p.into_inner());
            if is_stdout {
                if let Some(st) = parse_status_line(&line) {
                    o.status = Some(st);
                }
                o.stdout.push(line);
            } else {
                o.stderr.push(line);
            }
        }
    })
}

impl Daemon {
    /// Spawns `cmd` (stdout and stderr piped) and starts reading its output.
    pub fn spawn(name: &str, mut cmd: Command) -> Daemon {
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let out = Arc::new(Mutex::new(Output::default()));
        let readers = vec![
            reader(
                child.stdout.take().expect("piped stdout"),
                out.clone(),
                true,
            ),
            reader(
                child.stderr.take().expect("piped stderr"),
                out.clone(),
                false,
            ),
        ];
        Daemon {
            name: name.to_string(),
            child,
            out,
            readers,
            exit: None,
        }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn output(&self) -> std::sync::MutexGuard<'_, Output> {
        self.out.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Its latest status line.
    pub fn status(&self) -> Option<StatusLine> {
        self.output().status.clone()
    }

    /// Its stderr so far.
    pub fn stderr(&self) -> String {
        self.output().stderr.join("\n")
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        if self.exit.is_none() {
            self.exit = self.child.try_wait().ok().flatten();
        }
        self.exit.is_none()
    }

    /// Waits until `pred` holds for its latest status line or its stderr, for at most `limit`.
    /// Panics (with its stderr) when it does not, or when the process ended first.
    pub fn wait_for(
        &mut self,
        what: &str,
        limit: Duration,
        pred: impl Fn(Option<&StatusLine>, &[String]) -> bool,
    ) {
        let t0 = Instant::now();
        loop {
            {
                let o = self.output();
                if pred(o.status.as_ref(), &o.stderr) {
                    return;
                }
            }
            if !self.running() {
                panic!(
                    "{} ended before {what}: {:?}\nstderr:\n{}",
                    self.name,
                    self.exit,
                    self.stderr()
                );
            }
            if t0.elapsed() > limit {
                panic!(
                    "{}: no {what} within {limit:?}\nstderr:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits until its status line shows plant time `t_s` or later.
    pub fn wait_for_time(&mut self, t_s: f64, limit: Duration) {
        self.wait_for(&format!("status at t >= {t_s} s"), limit, |st, _| {
            st.is_some_and(|s| s.t_s >= t_s)
        });
    }

    /// Waits until a stderr line contains `text`.
    pub fn wait_for_stderr(&mut self, text: &str, limit: Duration) {
        self.wait_for(&format!("stderr line with `{text}`"), limit, |_, err| {
            err.iter().any(|l| l.contains(text))
        });
    }

    /// Sends `sig` to it (by its pid, while it is our unreaped child).
    pub fn signal(&mut self, sig: i32) {
        if self.running() {
            // SAFETY: kill(2) on the pid of our own child, not yet reaped (so not reused).
            unsafe {
                libc::kill(self.child.id() as libc::pid_t, sig);
            }
        }
    }

    /// `kill -9`.
    pub fn kill9(&mut self) {
        self.signal(libc::SIGKILL);
    }

    /// Waits for it to end, at most `limit` (then kills it and panics), and collects its output.
    pub fn finish(mut self, limit: Duration) -> Done {
        let t0 = Instant::now();
        while self.running() {
            if t0.elapsed() > limit {
                self.kill9();
                let _ = self.child.wait();
                panic!(
                    "{} did not finish within {limit:?}\nstderr:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let status = match self.exit {
            Some(s) => s,
            None => self.child.wait().expect("wait"),
        };
        for h in self.readers.drain(..) {
            let _ = h.join();
        }
        let o = self.output();
        Done {
            status,
            stdout: o.stdout.join("\n"),
            stderr: o.stderr.join("\n"),
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.running() {
            self.kill9();
            let _ = self.child.wait();
        }
    }
}

/// The direct children of process `pid` (from `/proc/<pid>/task/*/children`).
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
            out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
        }
    }
    out
}

/// The command name of process `pid` (`/proc/<pid>/comm`).
pub fn comm_of(pid: u32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .ok()
        .map(|s| s.trim().to_string())
}

/// Reads `dir/plant.json` with the daemon's own type (its schema version checked).
pub fn plant_summary(dir: &Path) -> PlantSummary {
    let path = dir.join("plant.json");
    files::read(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Reads `dir/controller.json` with the daemon's own type (its schema version checked).
pub fn controller_summary(dir: &Path) -> ControllerSummary {
    let path = dir.join("controller.json");
    files::read(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The fault entry of `kind` in a summary's `faults`, if there is one.
pub fn fault_of(faults: &[Fault], kind: FaultKind) -> Option<&Fault> {
    faults.iter().find(|f| f.kind == kind)
}

/// Reads `dir/report.json` (as JSON: the tests check its keys), its schema version checked.
pub fn report(dir: &Path) -> serde_json::Value {
    crate::run::read_report(dir)
}

/// The fault entry of `kind` in a report's `faults`, if there is one.
pub fn fault<'a>(report: &'a serde_json::Value, kind: &str) -> Option<&'a serde_json::Value> {
    report["faults"]
        .as_array()?
        .iter()
        .find(|f| f["kind"] == kind)
}

/// A CSV file with a header, every cell parsed as f64 (`NaN`, `inf` included).
#[derive(Debug, Clone)]
pub struct Csv {
    header: HashMap<String, usize>,
    /// The header's names, in order.
    pub names: Vec<String>,
    /// The rows.
    pub rows: Vec<Vec<f64>>,
}

impl Csv {
    /// Reads `path`; panics on a cell that is not a number.
    pub fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let mut lines = text.lines();
        let names: Vec<String> = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(str::to_string)
            .collect();
        let header = names
            .iter()
            .enumerate()
            .map(|(i, h)| (h.clone(), i))
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|v| {
                        v.parse()
                            .unwrap_or_else(|_| panic!("{}: `{v}` is not a number", path.display()))
                    })
                    .collect()
            })
            .collect();
        Csv {
            header,
            names,
            rows,
        }
    }

    /// Whether the column exists.
    pub fn has(&self, name: &str) -> bool {
        self.header.contains_key(name)
    }

    /// Column `name`.
    pub fn col(&self, name: &str) -> Vec<f64> {
        let i = *self
            .header
            .get(name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.names));
        self.rows.iter().map(|r| r[i]).collect()
    }

    /// Every cell that is not finite, as `(row, column name)`.
    pub fn non_finite(&self) -> Vec<(usize, String)> {
        let mut bad = Vec::new();
        for (r, row) in self.rows.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    bad.push((r, self.names[c].clone()));
                }
            }
        }
        bad
    }
}
