//! The default run directory, `runs/<mode>-<UTC timestamp>/` (contract.md), and writing the
//! files into it.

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

#[cfg(test)]
mod tests {
    use super::*;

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
