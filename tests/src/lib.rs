//! Helpers shared by fuzzloop's integration tests: running the built-in examples in-process with a
//! chosen period and method, error figures over a time window, comparing a run against a finer
//! reference run, and finding (or building) the `fuzzloop` binary for command-line tests.
//! [`run`] has the helpers of the two-process tests (`fuzzloop run` over real iceoryx2);
//! [`users`] a second OS user for the tests that need one; [`law_loop`] the controller's closed
//! loop in memory at a fixed period; [`plant_loop`] the plant's loop against a controller in
//! memory; [`external`] a plant program of another language in a world of its own. The tests
//! themselves are one binary, `tests/tests/suite`.

pub mod run;

pub mod daemon;
pub mod external;
pub mod inject;
pub mod law_loop;
pub mod plant_loop;
pub mod users;

use fuzzloop_controller::config::MethodChoice;
use fuzzloop_tools::runner::trace::{Trace, TraceLayout};
use fuzzloop_tools::sim::{self, LoadedConfig, SimOutcome, SimSettings};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Built-in example `n` (1, 2, 3), parsed.
pub fn example(n: u8) -> LoadedConfig {
    sim::load_example(n).unwrap_or_else(|e| panic!("built-in example {n} does not parse: {e}"))
}

/// Runs built-in example `n` in-process at `period` for its configured duration (20 s), with the
/// discretization `method` (`Auto` is the config's default).
pub fn run_example(n: u8, period: Duration, method: MethodChoice) -> SimOutcome {
    let mut cfg = example(n);
    cfg.file.controller.method = method;
    run_config(&cfg, period, None)
}

/// Runs a loaded config in-process at `period` (and `duration`, default: the config's).
pub fn run_config(cfg: &LoadedConfig, period: Duration, duration: Option<Duration>) -> SimOutcome {
    let settings = SimSettings::new(&cfg.file, Some(period), duration)
        .unwrap_or_else(|e| panic!("settings: {e}"));
    sim::run(cfg, &settings).unwrap_or_else(|e| panic!("config refused: {e}"))
}

/// The continuous-time proxy used by the trajectory tests: T = 0.1 ms with the Rosenbrock scheme
/// (spec §8: within a few 1e-4 of the continuous tail figures), computed once per example and test
/// binary.
pub fn reference_run(n: u8) -> &'static SimOutcome {
    static REFS: [OnceLock<SimOutcome>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    REFS[usize::from(n - 1)]
        .get_or_init(|| run_example(n, Duration::from_micros(100), MethodChoice::Rosenbrock))
}

/// max |f(row)| over the rows with t in [t0, t1].
pub fn window_max(trace: &Trace, t0: f64, t1: f64, f: impl Fn(&[f64]) -> f64) -> f64 {
    trace
        .rows()
        .filter(|r| r[0] >= t0 - 1e-12 && r[0] <= t1 + 1e-12)
        .map(|r| f(r).abs())
        .fold(0.0, f64::max)
}

/// max over t in [from, end] of |y_i(run) - y_i(reference)|, per output, at the times both runs
/// sampled (the reference's period must divide the run's).
pub fn output_deviation(run: &SimOutcome, reference: &SimOutcome, from: f64) -> Vec<f64> {
    let ratio = (run.report.period_s / reference.report.period_s).round() as usize;
    assert!(
        ratio >= 1,
        "the reference must be at least as fine as the run"
    );
    let l: &TraceLayout = &run.layout;
    (0..l.n())
        .map(|i| {
            run.trace
                .rows()
                .enumerate()
                .filter(|(_, r)| r[0] >= from)
                .filter_map(|(k, r)| {
                    let k_ref = k * ratio;
                    (k_ref < reference.trace.len()).then(|| {
                        let rr = reference.trace.row(k_ref);
                        assert!((rr[0] - r[0]).abs() < 1e-9, "time grids differ");
                        (r[l.y(i)] - rr[l.y(i)]).abs()
                    })
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

/// |actual / expected - 1| <= tol.
pub fn within_rel(actual: f64, expected: f64, tol: f64) -> bool {
    (actual / expected - 1.0).abs() <= tol
}

/// The `fuzzloop` binary of this build profile: `target/<profile>/fuzzloop`, next to the directory
/// of the test executable (`target/<profile>/deps/`).
///
/// Under cargo (`CARGO` is set), it is first brought up to date, once per test binary, with
/// `cargo build -p fuzzloop-tools --bin fuzzloop`: a test run of this package alone neither builds
/// other packages' binaries nor rebuilds a stale one, and a stale binary would test old code.
/// Cargo has released its build lock by the time it runs tests, so this does not deadlock (checked;
/// the build is bounded by a timeout all the same). It is a no-op when the binary is fresh. Outside
/// cargo, the binary must exist.
pub fn fuzzloop_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let profile_dir = profile_dir();
        let bin = profile_dir.join(format!("fuzzloop{}", std::env::consts::EXE_SUFFIX));
        cargo_build(&profile_dir, &["-p", "fuzzloop-tools", "--bin", "fuzzloop"]);
        assert!(
            bin.exists(),
            "{} is missing; build it with `cargo build -p fuzzloop-tools`",
            bin.display()
        );
        bin
    })
}

/// `target/<profile>/`, the directory of this build's binaries (the test executable runs from
/// `target/<profile>/deps/`).
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>")
        .to_path_buf()
}

/// Under cargo (`CARGO` set), runs `cargo build --quiet <args>` for this profile, bounded by a
/// timeout; a no-op outside cargo. See [`fuzzloop_bin`] for why tests build binaries themselves.
pub fn cargo_build(profile_dir: &Path, args: &[&str]) {
    let Some(cargo) = std::env::var_os("CARGO") else {
        return;
    };
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--quiet"]).args(args);
    if profile_dir.file_name().is_some_and(|p| p == "release") {
        cmd.arg("--release");
    }
    let mut child = cmd
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run cargo to build {}: {e}", args.join(" ")));
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) => {
                assert!(
                    status.success(),
                    "cargo build {} failed: {status}",
                    args.join(" ")
                );
                return;
            }
            Ok(None) if start.elapsed() > Duration::from_secs(600) => {
                let _ = child.kill();
                panic!(
                    "cargo build {} took over 10 minutes (a cargo lock?); build it first",
                    args.join(" ")
                );
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(200)),
            Err(e) => panic!("waiting for cargo: {e}"),
        }
    }
}

/// A fresh, empty directory under the system temp dir for one test (the caller removes it).
pub fn fresh_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fuzzloop-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A test's scratch directory ([`fresh_dir`]), removed when it goes out of scope unless the
/// test is failing (then its files are the evidence, and the path is in the failure's output).
#[derive(Debug)]
pub struct ScratchDir(PathBuf);

impl ScratchDir {
    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl std::ops::Deref for ScratchDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for ScratchDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty scratch directory for one test, removed after it passes.
pub fn scratch_dir(name: &str) -> ScratchDir {
    ScratchDir(fresh_dir(name))
}
