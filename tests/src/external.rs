//! Helpers shared by the external-plant and handshake tests (`external_*.rs`, `handshake_*.rs`):
//! the Python interpreter with `iceoryx2` and `plant.py`, and, on top of
//! [`crate::daemon`] (the binaries of this build, the cross-process core lock, one
//! isolated iceoryx2 world per test, the CSV reader), commands for any program in a world and
//! waiting for a plain child process.

use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

#[allow(unused_imports)] // each test file uses some of them
pub use crate::daemon::{CoreLock, Csv, Done, bin_dir};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is in the repository")
        .to_path_buf()
}

/// `examples/python-plant/plant.py`.
pub fn plant_py() -> PathBuf {
    repo().join("examples/python-plant/plant.py")
}

/// The Python interpreter to run `plant.py` with: `$FUZZLOOP_PYTHON`, else `python3`, when it
/// can `import iceoryx2`. `None` (and a clear message on stderr) otherwise: the caller skips.
pub fn python() -> Option<String> {
    static PY: OnceLock<Option<String>> = OnceLock::new();
    PY.get_or_init(|| {
        let py = std::env::var("FUZZLOOP_PYTHON").unwrap_or_else(|_| "python3".into());
        let ok = Command::new(&py)
            .args(["-c", "import iceoryx2"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            eprintln!(
                "SKIPPED: `{py} -c \"import iceoryx2\"` fails, so the Python plant cannot run. \
                 Install it with `{py} -m pip install -r examples/python-plant/requirements.txt` \
                 (.ci/run does), or point FUZZLOOP_PYTHON at an interpreter that has it."
            );
        }
        ok.then_some(py)
    })
    .clone()
}

/// One test's isolated world ([`crate::daemon::World`]: loop name, iceoryx2 prefix and
/// root, output directory, all removed after a passing test), with the external tests' own
/// commands.
pub struct World {
    inner: crate::daemon::World,
    /// The directory for the run's files.
    pub dir: PathBuf,
}

impl Deref for World {
    type Target = crate::daemon::World;
    fn deref(&self) -> &Self::Target {
        &self.inner
    }
}

impl World {
    /// A fresh world named after the test.
    pub fn new(test: &str) -> Self {
        let inner = crate::daemon::World::new(test);
        World {
            dir: inner.base.clone(),
            inner,
        }
    }

    /// The root as the environment variable spells it.
    pub fn root_env(&self) -> String {
        self.inner.root_arg()
    }

    /// A command on `program` in this world: the iceoryx2 variables set, output piped.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        self.inner.command_for(program)
    }

    /// A command on one of this build's binaries.
    pub fn bin(&self, name: &str) -> Command {
        self.inner.command(name)
    }

    /// `plant.py` with `args` and `--loop-name`, under `python`.
    pub fn python_plant(&self, python: &str, args: &[&str]) -> Command {
        let mut c = self.command(python);
        c.arg(plant_py())
            .args(args)
            .args(["--loop-name", &self.name]);
        c
    }
}

/// Spawns `cmd`.
pub fn spawn(mut cmd: Command) -> Child {
    cmd.spawn().unwrap_or_else(|e| panic!("spawn {cmd:?}: {e}"))
}

/// Waits for `child` for at most `limit`; past that, kills it (this child only) and fails.
pub fn finish(mut child: Child, what: &str, limit: Duration) -> Done {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "{what} did not finish within {limit:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    Done {
        status: out.status,
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {}: {e}", path.display()))
}
