//! Disk space for a run's files, reserved before tick 0.
//!
//! Everything a run writes after its loop (the daemons' CSV, interval log and summary; the
//! merge's trace.csv, report.json and plots) is estimated from above ([`csv_bytes`] and friends)
//! before the first tick. [`check_free`] refuses a directory whose filesystem has less room
//! than that, naming the path and the bytes; [`Reservation::take`] then holds the room of each
//! file with `fallocate`, in the temporary file that [`crate::out_dir::write_file`] later
//! writes that file through, in place, before renaming it. The room is never given back
//! between the reservation and the write, so another process that fills the disk during the
//! run, or at the merge, takes none of it. Room held by a killed daemon is given back by the
//! merge ([`remove_stale`]). A write that fails anyway (a file larger than its estimate, a
//! filesystem without `fallocate`) leaves no cut file: the old file, or none, stays.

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

/// The names of the files a daemon of `role` (`plant`, `controller`) writes after its loop,
/// in the run directory: the ones its [`Reservation`] holds the room of.
pub fn daemon_files(role: &str) -> [String; 3] {
    ["csv", "hlog", "json"].map(|ext| format!("{role}.{ext}"))
}

/// Removes the room that killed daemons held in `dir` for their files, which they will never
/// write (the merge reads their flight records instead); also the older `.<who>.reserve` form.
pub fn remove_stale(dir: &Path) {
    for role in ["plant", "controller"] {
        for name in daemon_files(role) {
            let _ = std::fs::remove_file(crate::out_dir::tmp_path(&dir.join(name)));
        }
    }
    for who in ["plant", "controller", "run"] {
        let _ = std::fs::remove_file(dir.join(format!(".{who}.reserve")));
    }
}

/// Room held for named files until they are written into it (see the module docs): one
/// allocated file per name, under the temporary name [`crate::out_dir::write_file`] writes
/// through. That function writes into it in place, trims it to what it wrote and renames it, so
/// that no block of the room goes back to the filesystem before the file holds it: another
/// process filling the disk meanwhile takes nothing the files need. Dropped, a reservation gives
/// back the room of every file not written.
#[derive(Debug)]
pub struct Reservation {
    slots: Vec<PathBuf>,
}

impl Reservation {
    /// Holds, for each `(name, bytes)` of `files`, `bytes` for the file `name` of `dir` (which
    /// must exist). A filesystem without `fallocate` is checked with [`check_free`] instead.
    pub fn take(dir: &Path, files: &[(String, u64)]) -> Result<Self, SpaceError> {
        use std::os::fd::AsRawFd;
        let total: u64 = files.iter().map(|f| f.1).sum();
        let mut held = Reservation { slots: Vec::new() };
        for (name, bytes) in files {
            let path = crate::out_dir::tmp_path(&dir.join(name));
            let file = std::fs::File::create(&path).map_err(|e| SpaceError::Io {
                path: path.clone(),
                source: e,
            })?;
            held.slots.push(path.clone());
            if *bytes == 0 {
                continue;
            }
            // SAFETY: a valid descriptor and a length that fits off_t.
            let rc = unsafe { libc::fallocate(file.as_raw_fd(), 0, 0, *bytes as libc::off_t) };
            if rc == 0 {
                continue;
            }
            let e = std::io::Error::last_os_error();
            drop(file);
            // Give back what is held before saying how much is free.
            drop(held);
            return match e.raw_os_error() {
                Some(libc::ENOSPC) | Some(libc::EFBIG) => Err(too_small(
                    dir,
                    total,
                    free_bytes(dir).unwrap_or(0),
                    FILES,
                    FILES_HINT,
                )),
                Some(libc::EOPNOTSUPP) => {
                    check_free(dir, total)?;
                    Ok(Reservation { slots: Vec::new() })
                }
                _ => Err(SpaceError::Io { path, source: e }),
            };
        }
        Ok(held)
    }

    /// Gives back the room of the files not written (as dropping it does).
    pub fn release(self) {}
}

impl Drop for Reservation {
    fn drop(&mut self) {
        for p in self.slots.drain(..) {
            let _ = std::fs::remove_file(p);
        }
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
        let files = [("a.csv".to_string(), 1 << 20), ("a.json".to_string(), 4096)];
        let r = Reservation::take(&dir, &files).unwrap();
        let slot = crate::out_dir::tmp_path(&dir.join("a.csv"));
        assert!(std::fs::metadata(&slot).unwrap().len() >= 1 << 20);
        // Written in place: the file holds what was written, not the room around it.
        crate::out_dir::write_file(&dir.join("a.csv"), |w| writeln!(w, "t,y")).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("a.csv")).unwrap(), "t,y\n");
        assert!(!slot.exists());
        let unwritten = crate::out_dir::tmp_path(&dir.join("a.json"));
        assert!(unwritten.exists());
        r.release();
        assert!(!unwritten.exists());
        let e = Reservation::take(&dir, &[("b.csv".to_string(), 1 << 62)]).unwrap_err();
        assert!(e.to_string().contains("bytes free"), "{e}");
        assert!(!crate::out_dir::tmp_path(&dir.join("b.csv")).exists());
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
