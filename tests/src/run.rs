//! Helpers of the two-process tests: build the three binaries once, give each test a loop of its
//! own (loop name, iceoryx2 file prefix and root directory), run `fuzzloop run` as a child with a
//! timeout, find its daemons among its children, and look for iceoryx2 files left behind.
//!
//! **Isolation.** Each [`Isolation`] has a loop name (`t-<test>-<pid>`), so that its services
//! never meet another loop's, and moves every iceoryx2 file: `FUZZLOOP_IOX_PREFIX` (iceoryx2's
//! `global.prefix`, the prefix of its `/dev/shm` files) and `FUZZLOOP_IOX_ROOT` (its
//! `global.root-path`; both default to this OS user's own domain), which the daemons read
//! (`fuzzloop_transport::iox::{ENV_PREFIX, ENV_ROOT}`). Every file of the test's loop is then
//! attributable: the `/dev/shm` entries that start with the prefix and the files under the root.
//! [`Isolation::cleanup`] removes them, so that even a test that killed a daemon (whose files
//! iceoryx2 cannot remove) leaves nothing behind.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The environment variables the daemons read for iceoryx2's `global.prefix` and
/// `global.root-path`.
pub use fuzzloop_transport::iox::{ENV_PREFIX, ENV_ROOT};

/// Set in every `fuzzloop run` a test starts: no stall floor before the run.
pub const ENV_NO_FLOOR: &str = "FUZZLOOP_NO_FLOOR";

/// The binaries `fuzzloop run` needs, of this build.
#[derive(Debug, Clone)]
pub struct RunBins {
    /// `fuzzloop`.
    pub fuzzloop: PathBuf,
    /// `plant-daemon`.
    pub plant: PathBuf,
    /// `controller-daemon`.
    pub controller: PathBuf,
}

/// Builds `fuzzloop`, `plant-daemon` and `controller-daemon` once per test binary, with one
/// nested `cargo build -p fuzzloop-tools -p fuzzloop-plant -p fuzzloop-controller` (see
/// [`crate::fuzzloop_bin`] for why), and returns their paths.
pub fn run_bins() -> &'static RunBins {
    static BINS: OnceLock<RunBins> = OnceLock::new();
    BINS.get_or_init(|| {
        let dir = crate::profile_dir();
        crate::cargo_build(
            &dir,
            &[
                "-p",
                "fuzzloop-tools",
                "-p",
                "fuzzloop-plant",
                "-p",
                "fuzzloop-controller",
            ],
        );
        let bin = |name: &str| {
            let p = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
            assert!(p.exists(), "{} is missing", p.display());
            p
        };
        RunBins {
            fuzzloop: bin("fuzzloop"),
            plant: bin("plant-daemon"),
            controller: bin("controller-daemon"),
        }
    })
}

/// A loop of one test's own: loop name, iceoryx2 prefix and root, and a scratch directory.
#[derive(Debug, Clone)]
pub struct Isolation {
    /// `t-<test>-<pid>`.
    pub loop_name: String,
    /// iceoryx2's file prefix (`fzt<pid><test>_`).
    pub prefix: String,
    /// iceoryx2's root directory, inside [`dir`](Self::dir).
    pub root: PathBuf,
    /// The test's scratch directory (run directories go here too).
    pub dir: PathBuf,
}

impl Isolation {
    /// A fresh isolation for `test` (letters, digits and `_` only).
    pub fn new(test: &str) -> Self {
        let pid = std::process::id();
        let dir = crate::fresh_dir(&format!("run-{test}"));
        let root = dir.join("iox2-root");
        std::fs::create_dir_all(&root).expect("create the iceoryx2 root");
        let short: String = test
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(12)
            .collect();
        let iso = Isolation {
            loop_name: format!("t-{}-{pid}", test.replace('_', "-")),
            prefix: format!("fzt{pid}{short}_"),
            root,
            dir,
        };
        iso.remove_shm();
        iso
    }

    /// `fuzzloop run --loop-name <name> <args>` with the isolation's environment, stdout and stderr
    /// piped.
    pub fn fuzzloop_run(&self, args: &[&str]) -> Command {
        self.fuzzloop("run", args)
    }

    /// `fuzzloop <sub> --loop-name <name> <args>` (`run` or `soak`) with the isolation's
    /// environment, stdout and stderr piped.
    pub fn fuzzloop(&self, sub: &str, args: &[&str]) -> Command {
        let mut cmd = Command::new(&run_bins().fuzzloop);
        cmd.arg(sub)
            .args(["--loop-name", &self.loop_name])
            .args(args)
            .env(ENV_PREFIX, &self.prefix)
            .env(ENV_ROOT, &self.root)
            // No 2 s stall floor before each test's run (`fuzzloop run --no-floor`).
            .env(ENV_NO_FLOOR, "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        cmd
    }

    /// The `/dev/shm` entries with the isolation's prefix.
    pub fn shm_entries(&self) -> Vec<String> {
        let mut out: Vec<String> = std::fs::read_dir("/dev/shm")
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&self.prefix))
                    .collect()
            })
            .unwrap_or_default();
        out.sort();
        out
    }

    /// The files (not directories) under the iceoryx2 root.
    pub fn root_files(&self) -> Vec<PathBuf> {
        fn walk(p: &Path, out: &mut Vec<PathBuf>) {
            if let Ok(rd) = std::fs::read_dir(p) {
                for e in rd.filter_map(|e| e.ok()) {
                    let path = e.path();
                    if path.is_dir() {
                        walk(&path, out);
                    } else {
                        out.push(path);
                    }
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.root, &mut out);
        out.sort();
        out
    }

    fn remove_shm(&self) {
        for name in self.shm_entries() {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(name));
        }
    }

    /// Removes every file of the isolation: its `/dev/shm` entries and its scratch directory.
    pub fn cleanup(&self) {
        self.remove_shm();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The global management file iceoryx2 keeps in `/dev/shm` per prefix for the next node of that
/// prefix (`<prefix><hash>_node.0_10_0.global_mgmt`); it is not a file of any loop.
pub fn is_global_mgmt(name: &str) -> bool {
    name.ends_with(".global_mgmt")
}

/// What a finished child printed and how it ended.
#[derive(Debug, Clone)]
pub struct Finished {
    /// Its exit status.
    pub status: ExitStatus,
    /// Its stdout.
    pub stdout: String,
    /// Its stderr.
    pub stderr: String,
}

impl Finished {
    /// The exit code (`None` if a signal ended it).
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }

    /// The last line of stdout.
    pub fn last_line(&self) -> &str {
        self.stdout.lines().last().unwrap_or("")
    }
}

/// A running child whose pipes are drained by threads (so that it never blocks on a full pipe).
pub struct Running {
    /// The child.
    pub child: Child,
    out: Option<std::thread::JoinHandle<String>>,
    err: Option<std::thread::JoinHandle<String>>,
}

fn drain<R: Read + Send + 'static>(r: Option<R>) -> Option<std::thread::JoinHandle<String>> {
    r.map(|mut r| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    })
}

impl Running {
    /// Starts `cmd`.
    pub fn spawn(mut cmd: Command) -> Running {
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
        let out = drain(child.stdout.take());
        let err = drain(child.stderr.take());
        Running { child, out, err }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for it to end; after `timeout` it is killed (with its daemons, which get SIGTERM from
    /// the kernel when their parent dies) and the test fails.
    pub fn wait(mut self, timeout: Duration) -> Finished {
        let start = Instant::now();
        let status = loop {
            match self.child.try_wait().expect("try_wait") {
                Some(s) => break s,
                None if start.elapsed() > timeout => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    let err = self.err.take().map(|h| h.join().unwrap_or_default());
                    panic!(
                        "the child did not end within {timeout:?}; its stderr:\n{}",
                        err.unwrap_or_default()
                    );
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        };
        Finished {
            status,
            stdout: self
                .out
                .take()
                .map(|h| h.join().unwrap_or_default())
                .unwrap_or_default(),
            stderr: self
                .err
                .take()
                .map(|h| h.join().unwrap_or_default())
                .unwrap_or_default(),
        }
    }
}

/// Runs `cmd` to the end (see [`Running::wait`]).
pub fn run_to_end(cmd: Command, timeout: Duration) -> Finished {
    Running::spawn(cmd).wait(timeout)
}

/// The process ids of `parent`'s children whose command name (`/proc/<pid>/stat`'s `comm`,
/// at most 15 characters) is `comm`.
pub fn children_named(parent: u32, comm: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in rd.filter_map(|e| e.ok()) {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // "pid (comm) state ppid ..." — comm may contain spaces and parentheses: split at the last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = &stat[open + 1..close];
        let ppid = stat[close + 1..]
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse::<u32>().ok());
        if ppid == Some(parent) && name == comm {
            out.push(pid);
        }
    }
    out
}

/// Polls `f` every 10 ms until it returns `Some`, or `timeout` passes.
pub fn poll_until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Reads `dir/report.json`, checking its schema version.
pub fn read_report(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json"))
        .unwrap_or_else(|e| panic!("{}/report.json: {e}", dir.display()));
    let v: serde_json::Value = serde_json::from_str(&text).expect("report.json is JSON");
    assert_eq!(
        v["schema_version"],
        fuzzloop_tools::runner::report::SCHEMA_VERSION,
        "{}/report.json's schema_version",
        dir.display()
    );
    v
}

/// The keys of contract.md's `report.json` for `run`, as JSON pointers that must exist, and the
/// phases of `latency_ns` with the fields of each `P`.
pub const RUN_REPORT_KEYS: [&str; 21] = [
    "/schema_version",
    "/mode",
    "/example",
    "/config",
    "/method",
    "/period_s",
    "/duration_s",
    "/ticks",
    "/window_s",
    "/bounded",
    "/outputs",
    "/observer",
    "/commands",
    "/aborted",
    "/latency_ns",
    "/late_commands",
    "/overruns",
    "/rt/cores",
    "/rt/fifo_priority",
    "/rt/mlockall",
    "/rt/refused",
];

/// Checks that `report` has every field contract.md names for `run` (and `faults`), with the
/// types it gives them; returns the list of what is wrong (empty: all there).
pub fn missing_run_fields(report: &serde_json::Value) -> Vec<String> {
    let mut bad = Vec::new();
    for k in RUN_REPORT_KEYS {
        if report.pointer(k).is_none() {
            bad.push(format!("{k} missing"));
        }
    }
    for phase in ["wake", "y_oneway", "compute", "v_oneway", "control_delay"] {
        for f in ["p50", "p90", "p99", "p999", "p9999", "max", "count"] {
            let p = format!("/latency_ns/{phase}/{f}");
            if !report.pointer(&p).is_some_and(|v| v.is_u64()) {
                bad.push(format!("{p} missing or not an integer"));
            }
        }
    }
    for (k, ok) in [
        ("/late_commands", report["late_commands"].is_u64()),
        ("/overruns", report["overruns"].is_u64()),
        ("/faults", report["faults"].is_array()),
        ("/rt/cores", report["rt"]["cores"].is_array()),
        ("/rt/mlockall", report["rt"]["mlockall"].is_boolean()),
        ("/rt/refused", report["rt"]["refused"].is_array()),
        (
            "/rt/fifo_priority",
            report["rt"]["fifo_priority"].is_null() || report["rt"]["fifo_priority"].is_u64(),
        ),
        (
            "/window_s",
            report["window_s"].as_array().is_some_and(|a| a.len() == 2),
        ),
        (
            "/outputs/0/rms_err",
            report.pointer("/outputs/0/rms_err").is_some(),
        ),
        (
            "/outputs/0/max_abs_err",
            report.pointer("/outputs/0/max_abs_err").is_some(),
        ),
        (
            "/commands/0/max_abs",
            report.pointer("/commands/0/max_abs").is_some(),
        ),
    ] {
        if !ok {
            bad.push(format!("{k} has the wrong type or is missing"));
        }
    }
    if let Some(faults) = report["faults"].as_array() {
        for (i, f) in faults.iter().enumerate() {
            for k in [
                "kind",
                "count",
                "first_tick",
                "first_t_s",
                "ticks_to_safe",
                "detail",
            ] {
                if f.get(k).is_none() {
                    bad.push(format!("/faults/{i}/{k} missing"));
                }
            }
        }
    }
    if let Some(a) = report["aborted"].as_object() {
        for k in ["reason", "t_s"] {
            if !a.contains_key(k) {
                bad.push(format!("/aborted/{k} missing"));
            }
        }
    }
    bad
}
