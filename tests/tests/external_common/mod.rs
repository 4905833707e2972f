//! Helpers shared by the external-plant and handshake tests (`external_*.rs`, `handshake_*.rs`):
//! the binaries of this build, the Python interpreter with `iceoryx2`, one isolated iceoryx2
//! world per test (loop name, prefix, root, output directory), the cross-process lock of the
//! tests that pin cores, and small readers for the files a run writes.

#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The directory of this build's binaries (`target/<profile>`), with `fuzzloop`,
/// `controller-daemon` and `plant-daemon` brought up to date once per test process.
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
                "fuzzloop-controller",
                "-p",
                "fuzzloop-plant",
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
        for b in ["fuzzloop", "controller-daemon", "plant-daemon"] {
            assert!(dir.join(b).exists(), "{} is missing", dir.join(b).display());
        }
        dir
    })
}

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

/// Holds the cross-process lock of the tests that pin cores (the daemons pin 0 and 1): the same
/// file lock as `controller-daemon/tests/daemons.rs`, so the IPC tests run one at a time.
pub struct CoreLock(#[allow(dead_code)] std::fs::File);

impl CoreLock {
    /// Blocks until the lock is ours.
    pub fn take() -> Self {
        let path = std::env::temp_dir().join("fuzzloop-cores.lock");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .unwrap();
        f.lock()
            .unwrap_or_else(|e| panic!("lock {}: {e}", path.display()));
        CoreLock(f)
    }
}

/// One test's isolated world: loop name, iceoryx2 prefix and root, output directory. Dropping
/// it removes the world's iceoryx2 files and root.
pub struct World {
    /// The loop name.
    pub name: String,
    /// The iceoryx2 prefix (`FUZZLOOP_IOX_PREFIX`).
    pub prefix: String,
    /// The iceoryx2 root (`FUZZLOOP_IOX_ROOT`), with a final `/`.
    pub root: PathBuf,
    /// A scratch directory for the run's files.
    pub dir: PathBuf,
}

impl World {
    /// A fresh world named after the test.
    pub fn new(test: &str) -> Self {
        let tag = format!("{}-{test}", std::process::id());
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("external-{tag}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // Short: iceoryx2's event sockets live under the root (Unix socket paths <= 108 bytes).
        let root = std::env::temp_dir().join(format!("fzlx-{tag}"));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        World {
            name: format!("x{tag}"),
            prefix: format!("fzlx_{}_{test}_", std::process::id()),
            root,
            dir,
        }
    }

    /// The root as the environment variable spells it.
    pub fn root_env(&self) -> String {
        format!("{}/", self.root.display())
    }

    /// A command on `program` in this world: the iceoryx2 variables set, output piped.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("FUZZLOOP_IOX_PREFIX", &self.prefix)
            .env("FUZZLOOP_IOX_ROOT", self.root_env())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// A command on one of this build's binaries.
    pub fn bin(&self, name: &str) -> Command {
        self.command(bin_dir().join(name))
    }

    /// `plant.py` with `args` and `--loop-name`, under `python`.
    pub fn python_plant(&self, python: &str, args: &[&str]) -> Command {
        let mut c = self.command(python);
        c.arg(plant_py())
            .args(args)
            .args(["--loop-name", &self.name]);
        c
    }

    /// Files of this world left in /dev/shm (iceoryx2's per-prefix `global_mgmt` file aside) or
    /// under its root.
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
        left
    }
}

impl Drop for World {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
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

/// A finished process: exit status and output.
pub struct Done {
    /// Its exit status.
    pub status: ExitStatus,
    /// Its stdout.
    pub stdout: String,
    /// Its stderr.
    pub stderr: String,
}

impl Done {
    /// The exit code (`None` when a signal killed it).
    pub fn code(&self) -> Option<i32> {
        self.status.code()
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

/// A CSV file with a header row.
pub struct Csv {
    /// The column names, in order.
    pub names: Vec<String>,
    header: HashMap<String, usize>,
    /// The rows.
    pub rows: Vec<Vec<f64>>,
}

impl Csv {
    /// Reads `path`.
    pub fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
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
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        Csv {
            names,
            header,
            rows,
        }
    }

    /// Whether the file has column `name`.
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
}
