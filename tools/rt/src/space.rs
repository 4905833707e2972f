//! Disk space for a run's files, reserved before tick 0.
//!
//! Everything a run writes after its loop (the daemons' CSV, interval log and summary; the
//! merge's trace.csv, report.json and plots) is estimated from above ([`csv_bytes`] and friends)
//! before the first tick. [`check_free`] refuses a directory whose filesystem has less room
//! than that, naming the path and the bytes; [`Reservation::take`] then holds the room with
//! `fallocate` in a hidden file (`.<who>.reserve`), given back just before the files are
//! written ([`Reservation::release`]). A reservation left by a killed process is removed by the
//! merge ([`remove_stale`]). Files are written to a temporary name and renamed
//! ([`crate::out_dir::write_file`]), so a write that fails anyway leaves no cut file.

use std::path::{Path, PathBuf};

/// A float as the CSVs write it: Rust's shortest round-trip digits, positional for
/// 1e-5 ≤ |v| < 1e16 (and 0, NaN, inf), with an exponent otherwise (`1.5e-7`), so that no
/// value takes more than 24 characters (positional `{}` of 1e-300 takes 300). Every CSV reader
/// (Rust's `f64::from_str`, Python's `float`) reads both forms.
#[derive(Debug, Clone, Copy)]
pub struct CsvFloat(pub f64);

impl std::fmt::Display for CsvFloat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        let a = v.abs();
        if v == 0.0 || !v.is_finite() || (1e-5..1e16).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// The bytes a CSV of `rows` rows of `width` floats (plus `seq` and a flag column) can take
/// at most: a [`CsvFloat`] is at most 24 characters, a `seq` 20.
pub fn csv_bytes(rows: u64, width: usize) -> u64 {
    const HEADER: u64 = 4096;
    HEADER + rows * (21 + 25 * width as u64 + 3)
}

/// The bytes an interval log of `phases` phases over `seconds` can take (one interval per
/// second; a compressed histogram per phase and interval, seen at 1–2 KB, bounded at 8 KiB).
pub fn hlog_bytes(phases: usize, seconds: f64) -> u64 {
    4096 + (seconds.ceil() as u64 + 2) * phases as u64 * 8192
}

/// The bytes a JSON summary or report can take.
pub const JSON_BYTES: u64 = 256 * 1024;

/// The bytes one PNG plot can take (seen at 100–260 KB).
pub const PLOT_BYTES: u64 = 1024 * 1024;

/// Why there is not the room.
#[derive(Debug, thiserror::Error)]
pub enum SpaceError {
    /// The filesystem has less room than the run needs.
    #[error(
        "{path}: {what} need {bytes} bytes ({mib:.1} MiB) and its filesystem has {free} bytes \
         free; {hint}"
    )]
    TooSmall {
        /// The directory (or the reservation file).
        path: PathBuf,
        /// What needs the room (`the run's files`).
        what: &'static str,
        /// What to do.
        hint: &'static str,
        /// The bytes needed.
        bytes: u64,
        /// The same in MiB.
        mib: f64,
        /// The bytes free.
        free: u64,
    },
    /// The machine has less memory available than the recording needs.
    #[error(
        "{what} need {bytes} bytes ({mib:.1} MiB) of memory, and {available} bytes are available \
         (MemAvailable); shorten the run or lengthen its period"
    )]
    NoMemory {
        /// What needs it.
        what: &'static str,
        /// The bytes needed.
        bytes: u64,
        /// The same in MiB.
        mib: f64,
        /// MemAvailable.
        available: u64,
    },
    /// Another I/O failure.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
}

/// Free bytes (for an unprivileged user) of the filesystem holding `path` or its nearest
/// existing ancestor.
pub fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let mut p = path;
    while !p.exists() {
        p = p.parent()?;
    }
    let c = std::ffi::CString::new(p.as_os_str().as_bytes()).ok()?;
    // SAFETY: a zeroed statvfs is a valid out-value; `c` is NUL-terminated.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// Refuses `dir` when its filesystem has less than `bytes` free for the run's files.
pub fn check_free(dir: &Path, bytes: u64) -> Result<(), SpaceError> {
    check_free_for(dir, bytes, FILES, FILES_HINT)
}

/// Refuses `dir` when its filesystem has less than `bytes` free for `what` (the error says
/// `hint`).
pub fn check_free_for(
    dir: &Path,
    bytes: u64,
    what: &'static str,
    hint: &'static str,
) -> Result<(), SpaceError> {
    match free_bytes(dir) {
        Some(free) if free < bytes => Err(too_small(dir, bytes, free, what, hint)),
        _ => Ok(()),
    }
}

const FILES: &str = "the run's files";
const FILES_HINT: &str = "free some space, shorten the run, or choose another --out";

fn too_small(
    path: &Path,
    bytes: u64,
    free: u64,
    what: &'static str,
    hint: &'static str,
) -> SpaceError {
    SpaceError::TooSmall {
        path: path.to_path_buf(),
        what,
        hint,
        bytes,
        mib: bytes as f64 / (1024.0 * 1024.0),
        free,
    }
}

/// `MemAvailable` of /proc/meminfo, in bytes.
pub fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Refuses a recording of `bytes` that the machine's available memory cannot hold (checked
/// before tick 0: every page is touched then).
pub fn check_memory(what: &'static str, bytes: u64) -> Result<(), SpaceError> {
    match mem_available() {
        Some(available) if available < bytes => Err(SpaceError::NoMemory {
            what,
            bytes,
            mib: bytes as f64 / (1024.0 * 1024.0),
            available,
        }),
        _ => Ok(()),
    }
}

/// The reservation file of `who` in `dir`.
pub fn reserve_path(dir: &Path, who: &str) -> PathBuf {
    dir.join(format!(".{who}.reserve"))
}

/// Removes the reservations killed processes left in `dir`.
pub fn remove_stale(dir: &Path) {
    for who in ["plant", "controller", "run"] {
        let _ = std::fs::remove_file(reserve_path(dir, who));
    }
}

/// Room held in a file until the files are written (see the module docs). Dropped, it gives
/// the room back.
#[derive(Debug)]
pub struct Reservation {
    path: Option<PathBuf>,
}

impl Reservation {
    /// Holds `bytes` in `.<who>.reserve` of `dir` (which must exist). A filesystem without
    /// `fallocate` is checked with [`check_free`] instead.
    pub fn take(dir: &Path, who: &str, bytes: u64) -> Result<Self, SpaceError> {
        use std::os::fd::AsRawFd;
        let path = reserve_path(dir, who);
        let file = std::fs::File::create(&path).map_err(|e| SpaceError::Io {
            path: path.clone(),
            source: e,
        })?;
        // SAFETY: a valid descriptor and a length that fits off_t.
        let rc = unsafe { libc::fallocate(file.as_raw_fd(), 0, 0, bytes as libc::off_t) };
        if rc == 0 {
            return Ok(Reservation { path: Some(path) });
        }
        let e = std::io::Error::last_os_error();
        drop(file);
        let _ = std::fs::remove_file(&path);
        match e.raw_os_error() {
            Some(libc::ENOSPC) | Some(libc::EFBIG) => Err(too_small(
                dir,
                bytes,
                free_bytes(dir).unwrap_or(0),
                FILES,
                FILES_HINT,
            )),
            Some(libc::EOPNOTSUPP) => {
                check_free(dir, bytes)?;
                Ok(Reservation { path: None })
            }
            _ => Err(SpaceError::Io { path, source: e }),
        }
    }

    /// Gives the room back, to write the files into it.
    pub fn release(mut self) {
        self.remove();
    }

    fn remove(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        self.remove();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_is_read_and_a_recording_larger_than_it_refused() {
        let m = mem_available().expect("MemAvailable");
        assert!(m > 0);
        assert!(check_memory("a test's recording", 1024).is_ok());
        let e = check_memory("a test's recording", u64::MAX).unwrap_err();
        assert!(e.to_string().contains("MemAvailable"), "{e}");
    }

    #[test]
    fn a_reservation_holds_the_room_and_gives_it_back() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-space-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = Reservation::take(&dir, "t", 1 << 20).unwrap();
        let p = reserve_path(&dir, "t");
        assert!(std::fs::metadata(&p).unwrap().len() >= 1 << 20);
        r.release();
        assert!(!p.exists());
        let e = Reservation::take(&dir, "t", 1 << 62).unwrap_err();
        assert!(e.to_string().contains("bytes free"), "{e}");
        assert!(!p.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn csv_floats_round_trip_in_at_most_24_characters() {
        let hard = [
            -1.234_567_890_123_456_7e-308,
            f64::MIN_POSITIVE,
            -f64::MAX,
            -1.234_567_890_123_456_7e-5,
            -9.999_999_999_999_998e15,
            1e16,
            -0.1 - 0.2,
            0.0,
            -0.0,
            f64::NAN,
            f64::NEG_INFINITY,
            5e-324,
        ];
        for v in hard {
            let s = CsvFloat(v).to_string();
            assert!(s.len() <= 24, "{v}: {s}");
            let back: f64 = s.parse().unwrap();
            assert!(
                back == v || v.is_nan() && back.is_nan(),
                "{v} -> {s} -> {back}"
            );
        }
        assert_eq!(CsvFloat(0.001).to_string(), "0.001");
        assert_eq!(CsvFloat(1.5e-7).to_string(), "1.5e-7");
        let row = format!(
            "{},{}\n",
            u64::MAX,
            hard.map(|v| CsvFloat(v).to_string()).join(",")
        );
        assert!(
            (row.len() as u64) <= csv_bytes(1, hard.len()) - 4096,
            "{row}"
        );
    }
}
