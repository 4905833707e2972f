//! The default run directory, `runs/<mode>-<UTC timestamp>/` (contract.md), writing the files
//! into it, and the `--out` habit: a run refuses a non-empty directory unless `--force`
//! ([`prepare`]), and with `--force` first removes the files fuzzloop itself writes there
//! ([`is_ours`]), so that nothing stale is left looking like the new run's.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// `YYYYMMDDTHHMMSSZ` for a time given as seconds since the Unix epoch (UTC).
pub fn utc_stamp(unix_seconds: u64) -> String {
    let days = (unix_seconds / 86_400) as i64;
    let secs = unix_seconds % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        (secs / 60) % 60,
        secs % 60
    )
}

/// Howard Hinnant's days-to-civil algorithm: (year, month, day) of a day count since 1970-01-01.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// `runs/<mode>-<UTC timestamp>` for now (`runs/sim-20261213T091500Z`).
pub fn default_out_dir(mode: &str) -> PathBuf {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{mode}-{}", utc_stamp(now)))
}

/// The temporary name a file is written under before it is renamed (`.trace.csv.tmp`), which
/// also holds its reserved room ([`crate::space::Reservation`]).
pub fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Writes a file through a buffer, naming the path in the error.
///
/// The file is written under [`tmp_path`] and renamed: a write that fails (a full disk) leaves
/// the file as it was, never cut. Where a [`crate::space::Reservation`] holds the file's room
/// in that temporary file, it is written in place (opened without truncating, trimmed to what
/// was written), so that the room is the file's from the reservation to the rename.
pub fn write_file(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let tmp = tmp_path(path);
    let named =
        |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    let f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&tmp)
        .map_err(named)?;
    let mut w = Counted {
        inner: std::io::BufWriter::new(f),
        bytes: 0,
    };
    let done = write(&mut w)
        .and_then(|_| w.flush())
        .and_then(|_| {
            let bytes = w.bytes;
            w.inner
                .into_inner()
                .map_err(|e| e.into_error())?
                .set_len(bytes)
        })
        .and_then(|_| std::fs::rename(&tmp, path));
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done.map_err(named)
}

/// A writer that counts the bytes it took.
struct Counted<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counted<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// The files fuzzloop's commands write into a run directory, by name: `sim`, `run`, `merge`,
/// `soak`, `sweep`, `bench` and the daemons (docs/files.md lists each).
const OUR_FILES: [&str; 20] = [
    "trace.csv",
    "report.json",
    "config.toml",
    "plant.csv",
    "controller.csv",
    "telemetry.csv",
    "plant.json",
    "controller.json",
    "plant.hlog",
    "controller.hlog",
    "plant.log",
    "controller.log",
    "plant.flight",
    "controller.flight",
    "sweep.json",
    "sweep.md",
    "soak.json",
    "bench.json",
    "bench.md",
    "bench-config.toml",
];

/// The subdirectories `fuzzloop bench` writes (its loop runs, histograms and logs) and
/// `sweep --real`'s `real/` (its runs), removed whole by `--force`.
const OUR_DIRS: [&str; 7] = ["loop", "matrix", "sweep", "size", "hlog", "logs", "real"];

/// Whether `name`, a file in a run directory, is one fuzzloop writes: the names of
/// [`OUR_FILES`], every `*.png` and `*.hlog`, bench's `bench-config-*.toml` and
/// `size-config-*.toml`, and the temporary `.<name>.tmp` of [`write_file`].
pub fn is_ours(name: &str) -> bool {
    OUR_FILES.contains(&name)
        || name.ends_with(".png")
        || name.ends_with(".hlog")
        || (name.ends_with(".toml")
            && (name.starts_with("bench-config-") || name.starts_with("size-config-")))
        || (name.starts_with('.') && name.ends_with(".tmp"))
}

/// Why an `--out` directory was refused.
#[derive(Debug, thiserror::Error)]
pub enum OutDirError {
    /// The directory has files in it and `--force` was not given (exit 2).
    #[error(
        "--out {0} is not empty: choose another directory, or pass --force to write into it (fuzzloop's own files there are removed first)"
    )]
    NotEmpty(PathBuf),
    /// The directory could not be read, or a file in it removed (exit 1).
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// The `--out` habit of `sim`, `run`, `bench`, `soak` and `sweep`: a directory that does not
/// exist or is empty is taken as it is; a non-empty one is refused unless `force`, and with
/// `force` the files fuzzloop writes ([`is_ours`], and bench's subdirectories) are removed from
/// it first. Returns the names removed; anything else in the directory is left alone.
pub fn prepare(dir: &Path, force: bool) -> Result<Vec<String>, OutDirError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutDirError::Io { path, source }
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(dir)(e)),
    };
    let mut names = Vec::new();
    for e in entries {
        let e = e.map_err(io(dir))?;
        names.push(e.file_name().to_string_lossy().into_owned());
    }
    if names.is_empty() {
        return Ok(Vec::new());
    }
    if !force {
        return Err(OutDirError::NotEmpty(dir.to_path_buf()));
    }
    names.sort();
    let mut removed = Vec::new();
    for name in names {
        let path = dir.join(&name);
        let meta = std::fs::symlink_metadata(&path).map_err(io(&path))?;
        if meta.is_dir() && OUR_DIRS.contains(&name.as_str()) {
            std::fs::remove_dir_all(&path).map_err(io(&path))?;
        } else if !meta.is_dir() && is_ours(&name) {
            std::fs::remove_file(&path).map_err(io(&path))?;
        } else {
            continue;
        }
        removed.push(name);
    }
    Ok(removed)
}

/// The one line a command prints (on stderr) for what [`prepare`] removed, if anything.
pub fn removed_line(dir: &Path, removed: &[String]) -> Option<String> {
    (!removed.is_empty()).then(|| {
        format!(
            "--force: removed {} earlier file(s) of fuzzloop from {}: {}",
            removed.len(),
            dir.display(),
            removed.join(", ")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prepare_refuses_a_non_empty_dir_and_force_removes_only_ours() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-prepare-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // Missing, then empty: taken.
        assert!(prepare(&dir, false).unwrap().is_empty());
        std::fs::create_dir_all(dir.join("loop/a")).unwrap();
        std::fs::remove_dir_all(dir.join("loop")).unwrap();
        assert!(prepare(&dir, false).unwrap().is_empty());
        for f in [
            "y2.png",
            "x21.png",
            "trace.csv",
            "notes.txt",
            ".trace.csv.tmp",
        ] {
            std::fs::write(dir.join(f), "old").unwrap();
        }
        std::fs::create_dir_all(dir.join("hlog")).unwrap();
        std::fs::write(dir.join("hlog/loop-x.hlog"), "old").unwrap();
        std::fs::create_dir_all(dir.join("mine")).unwrap();
        let e = prepare(&dir, false).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, OutDirError::NotEmpty(_))
                && msg.contains(&dir.display().to_string())
                && msg.contains("--force"),
            "{msg}"
        );
        let removed = prepare(&dir, true).unwrap();
        assert_eq!(
            removed,
            [".trace.csv.tmp", "hlog", "trace.csv", "x21.png", "y2.png"]
        );
        let mut left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["mine", "notes.txt"]);
        assert!(removed_line(&dir, &removed).unwrap().contains("y2.png"));
        assert_eq!(removed_line(&dir, &[]), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stamps_known_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        // 2000-02-29 12:34:56 UTC (a leap day in a century leap year)
        assert_eq!(utc_stamp(951_827_696), "20000229T123456Z");
        // 2026-12-13 09:15:00 UTC
        assert_eq!(utc_stamp(1_797_153_300), "20261213T091500Z");
    }

    #[test]
    fn write_file_writes_and_names_the_path_in_errors() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-outdir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.txt");
        write_file(&f, |w| writeln!(w, "x = {}", 1)).unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "x = 1\n");
        let bad = dir.join("no/such/dir/b.txt");
        let e = write_file(&bad, |_| Ok(())).unwrap_err();
        assert!(e.to_string().contains("no/such/dir/b.txt"), "{e}");
        let e = write_file(&f, |_| Err(std::io::Error::other("full"))).unwrap_err();
        assert!(e.to_string().contains("a.txt: full"), "{e}");
        // A temporary file left longer (a reservation, or a killed write) is written over and
        // trimmed, never read back.
        std::fs::write(tmp_path(&f), vec![b'#'; 100]).unwrap();
        write_file(&f, |w| write!(w, "y")).unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "y");
        assert!(!tmp_path(&f).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
