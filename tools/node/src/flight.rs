//! The flight record: what a daemon records while it runs, kept in a file whose contents outlive
//! the process (a SIGKILL, a panic, a power-cut of the supervisor), so that `fuzzloop merge` can
//! still read it.
//!
//! **Where.** A file in a tmpfs (`/dev/shm` unless `FUZZLOOP_FLIGHT_DIR` names another),
//! `fuzzloop-flight-<pid>-<role>`, mapped `MAP_SHARED` and written in place by the loop, with a
//! symlink `<role>.flight` to it in the run directory. tmpfs has no writeback: a page once
//! written is never write-protected again, so after the pages are touched before tick 0 the loop
//! takes no page fault on the record (a file-backed mapping on a disk filesystem would fault again
//! after every writeback). The file is created at its full size with `fallocate` before tick 0
//! (a tmpfs too small to hold it is refused then, naming the bytes), so nothing is allocated in
//! the loop. At a clean exit the daemon writes its CSV, interval log and summary from it and
//! removes both; after a kill they stay, and the merge that reads them removes them.
//!
//! **Layout** (native-endian `u64` words; the reader is the same machine):
//!
//! | bytes | what |
//! |---|---|
//! | 0 .. 1 KiB | counters, at the word indexes `W_*` below, updated in place |
//! | 1 KiB .. 64 KiB | [`FlightMeta`] as JSON (its length in word `W_META_LEN`), written before tick 0 |
//! | 64 KiB .. | `capacity` rows of `1 + width (+ 1)` words: `seq`, the row's floats (bits), the flags (bit i: the i-th flag column) |
//! | then | per phase, `capacity` latency samples of 2 words: the tick's deadline, the value (ns) |
//!
//! **Commit.** A row's words are stored first, then (after a compiler fence) the row count: a
//! kill between the two leaves the row uncommitted, never cut. The counters (late commands,
//! overruns, rejections, watchdog trips) are stored with the row, once per tick. Nothing here
//! makes a system call, allocates or locks after [`FlightRecord::create`].

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{Ordering, compiler_fence};

use fuzzloop_rt::latency::LatencySet;
use fuzzloop_rt::space::CsvFloat;
use serde::{Deserialize, Serialize};

use crate::files::Mode;

/// `FZLFLT01`: the first word of a flight record.
pub const MAGIC: u64 = u64::from_le_bytes(*b"FZLFLT01");
/// The [`FlightMeta::schema_version`] this build writes and reads.
pub const FLIGHT_SCHEMA_VERSION: u32 = 2;
/// The bytes before the rows: counters and the JSON metadata.
pub const META_BYTES: usize = 64 * 1024;
/// The most rejection reasons a record counts.
pub const MAX_REASONS: usize = 32;
/// The most latency phases a record holds.
pub const MAX_PHASES: usize = 8;
/// The environment variable naming the directory of the live records (a tmpfs).
pub const FLIGHT_DIR_ENV: &str = "FUZZLOOP_FLIGHT_DIR";
/// The default directory of the live records.
pub const DEFAULT_FLIGHT_DIR: &str = "/dev/shm";

const WORD: usize = std::mem::size_of::<u64>();
const PAGE: usize = 4096;
const META_JSON_AT: usize = 1024;
const W_MAGIC: usize = 0;
const W_ROWS: usize = 1;
const W_DROPPED: usize = 2;
const W_START_NS: usize = 3;
const W_RUN_ID: usize = 4;
const W_LATE: usize = 5;
const W_OVERRUNS: usize = 6;
const W_TRIPS: usize = 7;
const W_FIRST_TRIP_SEQ: usize = 8;
const W_FIRST_TRIP_T: usize = 9;
const W_FIRST_REJECT_SEQ: usize = 10;
const W_FIRST_REJECT_T: usize = 11;
const W_META_LEN: usize = 12;
const W_SAMPLES: usize = 16;
const W_REJECTED: usize = W_SAMPLES + MAX_PHASES;
const NONE: u64 = u64::MAX;

/// What a record is of, written once before tick 0 (as JSON, in the record's first 64 KiB).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightMeta {
    /// [`FLIGHT_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `plant` or `controller`.
    pub role: String,
    /// `plant-daemon` or `controller-daemon`.
    pub daemon: String,
    /// The daemon's process id.
    pub pid: u32,
    /// The CSV's columns after `seq`.
    pub header: Vec<String>,
    /// The CSV's 0/1 flag columns, last (the plant's `late`, `skipped`), at most 64: one word
    /// of the row holds them, bit i the i-th (schema 2; schema 1 had one `flag`).
    pub flags: Vec<String>,
    /// The latency phases, in the daemon's order.
    pub phases: Vec<String>,
    /// The rejection reasons, in the daemon's order.
    pub reasons: Vec<String>,
    /// Rows (and samples per phase) the record holds.
    pub capacity: u64,
    /// T in seconds.
    pub period_s: f64,
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// How the loop runs.
    pub mode: Mode,
    /// The transport.
    pub transport: String,
}

/// The bytes of a record of `capacity` rows of `csv_width` floats (plus `seq` and the word of
/// the flag columns, if `flag`) and `phases` latency phases.
pub fn record_bytes(csv_width: usize, flag: bool, phases: usize, capacity: u64) -> u64 {
    let stride = 1 + csv_width + usize::from(flag);
    META_BYTES as u64 + (WORD * (stride + 2 * phases)) as u64 * capacity
}

impl FlightMeta {
    fn stride(&self) -> usize {
        1 + self.header.len() + usize::from(!self.flags.is_empty())
    }

    /// The record's size in bytes.
    pub fn bytes(&self) -> u64 {
        record_bytes(
            self.header.len(),
            !self.flags.is_empty(),
            self.phases.len(),
            self.capacity,
        )
    }

    /// The bytes one tick takes: a row and one sample per phase.
    pub fn bytes_per_tick(&self) -> u64 {
        (WORD * (self.stride() + 2 * self.phases.len())) as u64
    }

    fn rows_at(&self) -> usize {
        META_BYTES / WORD
    }

    fn samples_at(&self, phase: usize) -> usize {
        let cap = self.capacity as usize;
        self.rows_at() + cap * self.stride() + phase * 2 * cap
    }
}

/// Why a record could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The directory of the live records has not the room for this one.
    #[error(
        "the flight record {path} needs {bytes} bytes ({mib:.1} MiB) and its filesystem has \
         {free} bytes free: shorten the run, or point {FLIGHT_DIR_ENV} at a larger tmpfs"
    )]
    NoSpace {
        /// The record's path.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// The same in MiB.
        mib: f64,
        /// The free bytes seen.
        free: u64,
    },
    /// Any other I/O failure, naming the path.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// Not a flight record of this build.
    #[error("{path} is not a flight record of this version: {why}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

impl FlightError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        FlightError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

enum Backing {
    Heap(Vec<u64>),
    Mapped(memmap2::MmapMut),
}

/// Where a live record is (see the module docs).
#[derive(Debug, Clone)]
pub struct Live {
    /// The record itself, in the tmpfs.
    pub path: PathBuf,
    /// The symlink in the run directory.
    pub link: PathBuf,
}

/// A record being written (see the module docs).
pub struct FlightRecord {
    meta: FlightMeta,
    backing: Backing,
    live: Option<Live>,
    stride: usize,
    rows_at: usize,
    samples_at: [usize; MAX_PHASES],
    rows: u64,
    samples: [u64; MAX_PHASES],
}

impl std::fmt::Debug for FlightRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightRecord")
            .field("role", &self.meta.role)
            .field("rows", &self.rows)
            .field("live", &self.live)
            .finish()
    }
}

/// The directory of the live records: `FUZZLOOP_FLIGHT_DIR`, else `/dev/shm`.
pub fn flight_dir() -> PathBuf {
    std::env::var_os(FLIGHT_DIR_ENV)
        .filter(|v| !v.is_empty())
        .map_or_else(|| PathBuf::from(DEFAULT_FLIGHT_DIR), PathBuf::from)
}

/// The symlink to a role's live record in the run directory `dir`.
pub fn link_path(dir: &Path, role: &str) -> PathBuf {
    dir.join(format!("{role}.flight"))
}

impl FlightRecord {
    fn with_backing(meta: FlightMeta, backing: Backing, live: Option<Live>) -> Self {
        assert!(meta.phases.len() <= MAX_PHASES && meta.reasons.len() <= MAX_REASONS);
        let mut samples_at = [0; MAX_PHASES];
        for (p, at) in samples_at.iter_mut().enumerate().take(meta.phases.len()) {
            *at = meta.samples_at(p);
        }
        let mut r = FlightRecord {
            stride: meta.stride(),
            rows_at: meta.rows_at(),
            samples_at,
            meta,
            backing,
            live,
            rows: 0,
            samples: [0; MAX_PHASES],
        };
        let json = serde_json::to_vec(&r.meta).expect("the metadata serializes");
        assert!(
            META_JSON_AT + json.len() <= META_BYTES,
            "flight metadata of {} bytes",
            json.len()
        );
        let bytes = r.bytes_mut();
        bytes[META_JSON_AT..META_JSON_AT + json.len()].copy_from_slice(&json);
        r.put(W_META_LEN, json.len() as u64);
        for w in [
            W_FIRST_TRIP_SEQ,
            W_FIRST_REJECT_SEQ,
            W_FIRST_TRIP_T,
            W_FIRST_REJECT_T,
        ] {
            r.put(w, NONE);
        }
        r.put(W_MAGIC, MAGIC);
        r
    }

    /// A record in memory only (tests, and a loop driven in-process): the same code, no file.
    pub fn in_memory(meta: FlightMeta) -> Self {
        let words = meta.bytes() as usize / WORD;
        let mut v = vec![0u64; words];
        // Mapped now, not by page faults in the loop.
        for i in (0..words).step_by(PAGE / WORD) {
            // SAFETY: `i` is in bounds of `v`.
            unsafe { std::ptr::write_volatile(v.as_mut_ptr().add(i), 0) };
        }
        Self::with_backing(meta, Backing::Heap(v), None)
    }

    /// A live record in `dir` (a tmpfs), at its full size, every page touched, with its symlink
    /// `link` (see the module docs).
    pub fn create(meta: FlightMeta, dir: &Path, link: &Path) -> Result<Self, FlightError> {
        let path = dir.join(format!("fuzzloop-flight-{}-{}", meta.pid, meta.role));
        let bytes = meta.bytes();
        let _ = std::fs::remove_file(&path);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)
            .map_err(|e| FlightError::io(&path, e))?;
        if let Err(e) = reserve(&file, bytes) {
            drop(file);
            let _ = std::fs::remove_file(&path);
            return Err(if e.raw_os_error() == Some(libc::ENOSPC) {
                FlightError::NoSpace {
                    bytes,
                    mib: bytes as f64 / (1024.0 * 1024.0),
                    free: fuzzloop_rt::space::free_bytes(dir).unwrap_or(0),
                    path,
                }
            } else {
                FlightError::io(&path, e)
            });
        }
        // SAFETY: the file is ours (created just now, mode 0600) and nothing truncates it while
        // it is mapped.
        let map = unsafe { memmap2::MmapMut::map_mut(&file) }.map_err(|e| {
            let _ = std::fs::remove_file(&path);
            FlightError::io(&path, e)
        })?;
        let _ = std::fs::remove_file(link);
        if let Err(e) = std::os::unix::fs::symlink(&path, link) {
            let _ = std::fs::remove_file(&path);
            return Err(FlightError::io(link, e));
        }
        let mut r = Self::with_backing(
            meta,
            Backing::Mapped(map),
            Some(Live {
                path,
                link: link.to_path_buf(),
            }),
        );
        r.touch_every_page();
        Ok(r)
    }

    fn touch_every_page(&mut self) {
        let words = self.words_mut();
        let n = words.len();
        let p = words.as_mut_ptr();
        for i in (0..n).step_by(PAGE / WORD) {
            // SAFETY: `i < n`; a read-modify-write of a word of our own mapping.
            unsafe { std::ptr::write_volatile(p.add(i), std::ptr::read_volatile(p.add(i))) };
        }
    }

    /// The record's metadata.
    pub fn meta(&self) -> &FlightMeta {
        &self.meta
    }

    /// Where the live record is, if it is one.
    pub fn live(&self) -> Option<&Live> {
        self.live.as_ref()
    }

    fn words_mut(&mut self) -> &mut [u64] {
        match &mut self.backing {
            Backing::Heap(v) => v,
            Backing::Mapped(m) => {
                let len = m.len() / WORD;
                // SAFETY: the mapping is page-aligned, `len` words long and exclusively ours.
                unsafe { std::slice::from_raw_parts_mut(m.as_mut_ptr().cast::<u64>(), len) }
            }
        }
    }

    fn words(&self) -> &[u64] {
        match &self.backing {
            Backing::Heap(v) => v,
            Backing::Mapped(m) => {
                // SAFETY: as in `words_mut`, shared.
                unsafe { std::slice::from_raw_parts(m.as_ptr().cast::<u64>(), m.len() / WORD) }
            }
        }
    }

    fn bytes_mut(&mut self) -> &mut [u8] {
        match &mut self.backing {
            Backing::Heap(v) => {
                let len = v.len() * WORD;
                // SAFETY: a u64 buffer seen as its bytes.
                unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<u8>(), len) }
            }
            Backing::Mapped(m) => m,
        }
    }

    /// Stores a counter word where a reader after a kill will find it (not kept in a register,
    /// not moved before the stores it follows).
    #[inline]
    fn put(&mut self, w: usize, v: u64) {
        compiler_fence(Ordering::Release);
        let p = self.words_mut().as_mut_ptr();
        // SAFETY: `w` is one of the counter words, inside the first KiB.
        unsafe { std::ptr::write_volatile(p.add(w), v) };
    }

    /// Rows committed.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The row capacity.
    pub fn capacity(&self) -> u64 {
        self.meta.capacity
    }

    /// Writes a row and commits it; `flags` holds the flag columns' bits (bit i: the i-th), when
    /// the record has flag columns. Returns false (counting it as dropped) when full.
    #[inline]
    pub fn push_row(&mut self, seq: u64, parts: &[&[f64]], flags: Option<u64>) -> bool {
        if self.rows >= self.meta.capacity {
            let d = self.words()[W_DROPPED] + 1;
            self.put(W_DROPPED, d);
            return false;
        }
        let at = self.rows_at + self.rows as usize * self.stride;
        let stride = self.stride;
        let row = &mut self.words_mut()[at..at + stride];
        row[0] = seq;
        let mut i = 1;
        for p in parts {
            for v in *p {
                row[i] = v.to_bits();
                i += 1;
            }
        }
        if let Some(f) = flags {
            row[i] = f;
        }
        self.rows += 1;
        self.put(W_ROWS, self.rows);
        true
    }

    /// Rows that did not fit.
    pub fn dropped(&self) -> u64 {
        self.words()[W_DROPPED]
    }

    /// Writes one latency sample of phase `phase` (no-op when that phase is full).
    #[inline]
    pub fn push_sample(&mut self, phase: usize, at_ns: u64, value_ns: u64) {
        let k = self.samples[phase];
        if k >= self.meta.capacity {
            return;
        }
        let at = self.samples_at[phase] + 2 * k as usize;
        let w = self.words_mut();
        w[at] = at_ns;
        w[at + 1] = value_ns;
        self.samples[phase] = k + 1;
        self.put(W_SAMPLES + phase, k + 1);
    }

    /// Stores the loop's counters (once per tick, with the row).
    #[inline]
    pub fn put_counters(&mut self, c: &Counters<'_>) {
        self.put(W_LATE, c.late_commands);
        self.put(W_OVERRUNS, c.overruns);
        self.put(W_TRIPS, c.trips);
        self.put(W_START_NS, c.start_ns);
        self.put(W_RUN_ID, c.run_id);
        if c.trips > 0 && self.words()[W_FIRST_TRIP_SEQ] == NONE {
            self.put(W_FIRST_TRIP_SEQ, c.seq);
            self.put(W_FIRST_TRIP_T, c.t_s.to_bits());
        }
        if let Some((tick, t)) = c.first_reject
            && self.words()[W_FIRST_REJECT_SEQ] == NONE
        {
            self.put(W_FIRST_REJECT_SEQ, tick);
            self.put(W_FIRST_REJECT_T, t.to_bits());
        }
        for (i, n) in c.rejected.iter().enumerate().take(MAX_REASONS) {
            self.put(W_REJECTED + i, *n);
        }
    }

    /// The committed rows as a CSV (`seq`, the header, the flag columns), as the daemon writes it.
    pub fn write_csv<W: Write + ?Sized>(&self, out: &mut W) -> std::io::Result<()> {
        write_csv(&self.meta, self.words(), self.rows, out)
    }

    /// Removes the live file and its symlink (after a clean exit has written the files).
    pub fn remove(&mut self) {
        if let Some(l) = self.live.take() {
            let _ = std::fs::remove_file(&l.link);
            let _ = std::fs::remove_file(&l.path);
        }
    }
}

/// What [`FlightRecord::put_counters`] stores.
#[derive(Debug, Clone, Copy)]
pub struct Counters<'a> {
    /// The row's sequence number (for the first trip's tick).
    pub seq: u64,
    /// The row's t.
    pub t_s: f64,
    /// Late commands.
    pub late_commands: u64,
    /// Overruns.
    pub overruns: u64,
    /// Watchdog trips.
    pub trips: u64,
    /// The interval log's start.
    pub start_ns: u64,
    /// The run id.
    pub run_id: u64,
    /// The first rejection's tick and t.
    pub first_reject: Option<(u64, f64)>,
    /// Rejections by reason, in the meta's order.
    pub rejected: &'a [u64],
}

fn write_csv<W: Write + ?Sized>(
    meta: &FlightMeta,
    words: &[u64],
    rows: u64,
    out: &mut W,
) -> std::io::Result<()> {
    write!(out, "seq")?;
    for h in meta.header.iter().chain(&meta.flags) {
        write!(out, ",{h}")?;
    }
    writeln!(out)?;
    let stride = meta.stride();
    let width = meta.header.len();
    let at = meta.rows_at();
    for r in 0..rows as usize {
        let row = &words[at + r * stride..at + (r + 1) * stride];
        write!(out, "{}", row[0])?;
        for v in &row[1..1 + width] {
            write!(out, ",{}", CsvFloat(f64::from_bits(*v)))?;
        }
        if !meta.flags.is_empty() {
            let bits = row[1 + width];
            for i in 0..meta.flags.len() {
                write!(out, ",{}", (bits >> i) & 1)?;
            }
        }
        writeln!(out)?;
    }
    Ok(())
}

/// `fallocate` the whole file (tmpfs and most filesystems), else extend it and write its pages.
fn reserve(file: &File, bytes: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    // SAFETY: a valid descriptor and a length that fits off_t.
    let r = unsafe { libc::fallocate(file.as_raw_fd(), 0, 0, bytes as libc::off_t) };
    if r == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EOPNOTSUPP) {
        return file.set_len(bytes);
    }
    Err(e)
}

/// A record read back (after the daemon exited or was killed).
#[derive(Debug)]
pub struct FlightView {
    /// Its metadata.
    pub meta: FlightMeta,
    words: Vec<u64>,
    /// Rows committed.
    pub rows: u64,
    /// Rows that did not fit.
    pub dropped: u64,
    /// Samples committed per phase.
    pub samples: Vec<u64>,
    /// The interval log's start (tick 0's deadline), 0 before tick 0.
    pub start_ns: u64,
    /// The run id.
    pub run_id: u64,
    /// Late commands.
    pub late_commands: u64,
    /// Overruns.
    pub overruns: u64,
    /// Watchdog trips, and the first's tick and t.
    pub trips: u64,
    /// The first watchdog trip's tick and t.
    pub first_trip: Option<(u64, f64)>,
    /// Rejections by reason name.
    pub rejected: Vec<(String, u64)>,
    /// The first rejection's tick and t.
    pub first_reject: Option<(u64, f64)>,
}

impl FlightView {
    /// Reads the record at `path` (a symlink is followed).
    pub fn read(path: &Path) -> Result<Self, FlightError> {
        let bytes = std::fs::read(path).map_err(|e| FlightError::io(path, e))?;
        let bad = |why: String| FlightError::Format {
            path: path.to_path_buf(),
            why,
        };
        if bytes.len() < META_BYTES || bytes.len() % WORD != 0 {
            return Err(bad(format!("{} bytes", bytes.len())));
        }
        let words: Vec<u64> = bytes
            .chunks_exact(WORD)
            .map(|c| u64::from_ne_bytes(c.try_into().expect("8 bytes")))
            .collect();
        if words[W_MAGIC] != MAGIC {
            return Err(bad("no FZLFLT01 magic".into()));
        }
        let len = words[W_META_LEN] as usize;
        if META_JSON_AT + len > META_BYTES {
            return Err(bad(format!("metadata of {len} bytes")));
        }
        let meta: FlightMeta = serde_json::from_slice(&bytes[META_JSON_AT..META_JSON_AT + len])
            .map_err(|e| bad(e.to_string()))?;
        if meta.schema_version != FLIGHT_SCHEMA_VERSION {
            return Err(bad(format!("schema_version {}", meta.schema_version)));
        }
        if meta.bytes() != bytes.len() as u64 || meta.phases.len() > MAX_PHASES {
            return Err(bad(format!(
                "{} bytes where its metadata says {}",
                bytes.len(),
                meta.bytes()
            )));
        }
        let at = |w: usize| (words[w] != NONE).then_some(words[w]);
        let pair = |s: usize, t: usize| at(s).map(|s| (s, f64::from_bits(words[t])));
        let cap = meta.capacity;
        Ok(FlightView {
            rows: words[W_ROWS].min(cap),
            dropped: words[W_DROPPED],
            samples: (0..meta.phases.len())
                .map(|p| words[W_SAMPLES + p].min(cap))
                .collect(),
            start_ns: words[W_START_NS],
            run_id: words[W_RUN_ID],
            late_commands: words[W_LATE],
            overruns: words[W_OVERRUNS],
            trips: words[W_TRIPS],
            first_trip: pair(W_FIRST_TRIP_SEQ, W_FIRST_TRIP_T),
            rejected: meta
                .reasons
                .iter()
                .enumerate()
                .map(|(i, r)| (r.clone(), words[W_REJECTED + i]))
                .collect(),
            first_reject: pair(W_FIRST_REJECT_SEQ, W_FIRST_REJECT_T),
            meta,
            words,
        })
    }

    /// The committed rows as the daemon's CSV.
    pub fn write_csv<W: Write + ?Sized>(&self, out: &mut W) -> std::io::Result<()> {
        write_csv(&self.meta, &self.words, self.rows, out)
    }

    /// The t of the last committed row (the first float of a row), if any.
    pub fn last_t(&self) -> Option<f64> {
        (self.rows > 0).then(|| {
            let at = self.meta.rows_at() + (self.rows as usize - 1) * self.meta.stride();
            f64::from_bits(self.words[at + 1])
        })
    }

    /// The latency phases rebuilt from the samples (for the interval log and percentiles).
    pub fn latency(&self) -> Result<LatencySet, fuzzloop_rt::RtError> {
        let names: Vec<&str> = self.meta.phases.iter().map(String::as_str).collect();
        let cap = self.samples.iter().copied().max().unwrap_or(0) as usize + 1;
        let mut set = LatencySet::new(&names, fuzzloop_rt::latency::DEFAULT_MAX_NS, cap)?;
        for (p, name) in names.iter().enumerate() {
            let id = set.id(name).expect("a phase of the set");
            let at = self.meta.samples_at(p);
            for k in 0..self.samples[p] as usize {
                set.record(id, self.words[at + 2 * k], self.words[at + 2 * k + 1]);
            }
        }
        Ok(set)
    }
}

/// The live record a role left in `dir` (its symlink's target), if there is one.
pub fn left_in(dir: &Path, role: &str) -> Option<PathBuf> {
    let link = link_path(dir, role);
    std::fs::symlink_metadata(&link).ok()?;
    Some(link)
}

/// Removes a role's record and its symlink from `dir` (after a merge has read it).
pub fn remove_left(dir: &Path, role: &str) {
    let link = link_path(dir, role);
    if let Ok(target) = std::fs::read_link(&link) {
        let _ = std::fs::remove_file(target);
    }
    let _ = std::fs::remove_file(&link);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(capacity: u64) -> FlightMeta {
        FlightMeta {
            schema_version: FLIGHT_SCHEMA_VERSION,
            role: "plant".into(),
            daemon: "plant-daemon".into(),
            pid: std::process::id(),
            header: vec!["t".into(), "y1".into()],
            flags: vec!["late".into(), "skipped".into()],
            phases: vec!["wake".into(), "control_delay".into()],
            reasons: vec!["nan".into(), "stale".into()],
            capacity,
            period_s: 0.001,
            config: "example1".into(),
            loop_name: "l".into(),
            mode: Mode::Run,
            transport: "iceoryx2".into(),
        }
    }

    #[test]
    fn a_live_record_is_read_back_as_written_and_removed() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-flight-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = link_path(&dir, "plant");
        let mut r = FlightRecord::create(meta(3), &dir, &link).unwrap();
        assert!(r.push_row(0, &[&[0.0], &[1.5]], Some(0)));
        r.push_sample(1, 1000, 42);
        r.put_counters(&Counters {
            seq: 0,
            t_s: 0.0,
            late_commands: 2,
            overruns: 1,
            trips: 1,
            start_ns: 1000,
            run_id: 7,
            first_reject: Some((0, 0.0)),
            rejected: &[0, 3],
        });
        assert!(r.push_row(1, &[&[0.001], &[-2.0]], Some(1)));
        assert!(r.push_row(2, &[&[0.002], &[-3.0]], Some(2)));
        // Read while the writer still has it mapped, as after a kill.
        let v = FlightView::read(&link).unwrap();
        assert_eq!((v.rows, v.late_commands, v.overruns, v.trips), (3, 2, 1, 1));
        assert_eq!(v.first_trip, Some((0, 0.0)));
        assert_eq!(v.rejected[1], ("stale".to_string(), 3));
        assert_eq!(v.run_id, 7);
        let mut csv = Vec::new();
        v.write_csv(&mut csv).unwrap();
        assert_eq!(
            String::from_utf8(csv).unwrap(),
            "seq,t,y1,late,skipped\n0,0,1.5,0,0\n1,0.001,-2,1,0\n2,0.002,-3,0,1\n"
        );
        assert_eq!(v.last_t(), Some(0.002));
        let lat = v.latency().unwrap();
        assert_eq!(lat.get("control_delay").unwrap().samples().len(), 1);
        assert_eq!(lat.get("wake").unwrap().samples().len(), 0);
        let live = r.live().unwrap().path.clone();
        r.remove();
        assert!(!live.exists() && std::fs::symlink_metadata(&link).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_full_record_counts_what_does_not_fit() {
        let mut r = FlightRecord::in_memory(meta(1));
        assert!(r.push_row(0, &[&[0.0, 1.0]], Some(0)));
        assert!(!r.push_row(1, &[&[0.0, 1.0]], Some(0)));
        assert_eq!((r.rows(), r.dropped()), (1, 1));
        assert_eq!(r.meta().bytes_per_tick(), 8 * (4 + 4));
    }

    #[test]
    fn a_record_too_big_for_its_filesystem_is_refused_naming_the_bytes() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-flight-big-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // More than any disk here: 2^40 rows.
        let e = FlightRecord::create(meta(1 << 40), &dir, &link_path(&dir, "plant")).unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(e, FlightError::NoSpace { .. }) || text.contains("File too large"),
            "{text}"
        );
        assert!(
            std::fs::read_dir(&dir).unwrap().next().is_none(),
            "nothing left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
