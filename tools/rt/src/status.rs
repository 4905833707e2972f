//! The once-a-second status line of a daemon, written by the loop thread without formatting and
//! printed by a small thread of its own.
//!
//! The loop thread calls [`StatusBoard::publish`] (a handful of relaxed atomic stores, no
//! allocation, no lock, no system call) at most once per second; a printer thread
//! ([`StatusBoard::spawn_printer`]) wakes a few times a second, and when the board changed, formats
//! and prints one line to stdout:
//!
//! ```text
//! status {"tick": 4999, "t_s": 5.000, "p99_ns": {"wake": 1830, "control_delay": 14203}, "late_commands": 0, "overruns": 0}
//! ```
//!
//! `fuzzloop run` reads the lines of its daemons' stdout that start with `status ` and shows the
//! latest figures. The board is a sequence lock over atomics: a reader retries while the loop
//! thread is writing, so a line never mixes two updates.
//!
//! ```
//! use fuzzloop_rt::status::{StatusBoard, StatusUpdate};
//!
//! let board = StatusBoard::new(&["wake", "control_delay"]);
//! assert_eq!(board.line(), None);
//! board.publish(&StatusUpdate { tick: 999, t_s: 0.999, p99_ns: &[1_500, 12_000], late_commands: 0, overruns: 1 });
//! assert_eq!(
//!     board.line().unwrap(),
//!     r#"status {"tick": 999, "t_s": 0.999, "p99_ns": {"wake": 1500, "control_delay": 12000}, "late_commands": 0, "overruns": 1}"#
//! );
//! ```

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::thread::JoinHandle;
use std::time::Duration;

/// One status update, as the loop thread has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusUpdate<'a> {
    /// The latest tick index.
    pub tick: u64,
    /// Its plant time in seconds.
    pub t_s: f64,
    /// The p99 of each phase so far, in the order the board was created with (extra entries are
    /// ignored, missing ones read 0).
    pub p99_ns: &'a [u64],
    /// Late commands so far.
    pub late_commands: u64,
    /// Overruns so far.
    pub overruns: u64,
}

/// A consistent copy of the board.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusSnapshot {
    /// How many updates were published (1 for the first).
    pub updates: u64,
    /// The latest tick index.
    pub tick: u64,
    /// Its plant time in seconds.
    pub t_s: f64,
    /// `(phase, p99 ns)` per phase.
    pub p99_ns: Vec<(String, u64)>,
    /// Late commands so far.
    pub late_commands: u64,
    /// Overruns so far.
    pub overruns: u64,
}

impl StatusSnapshot {
    /// The line `status {...}` (JSON after the `status ` prefix).
    pub fn line(&self) -> String {
        let mut s = format!(
            "status {{\"tick\": {}, \"t_s\": {:.3}, \"p99_ns\": {{",
            self.tick,
            if self.t_s.is_finite() { self.t_s } else { 0.0 }
        );
        for (i, (name, v)) in self.p99_ns.iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            s.push('"');
            for c in name.chars() {
                if c == '"' || c == '\\' {
                    s.push('\\');
                }
                s.push(c);
            }
            s.push_str(&format!("\": {v}"));
        }
        s.push_str(&format!(
            "}}, \"late_commands\": {}, \"overruns\": {}}}",
            self.late_commands, self.overruns
        ));
        s
    }
}

#[derive(Debug)]
struct Board {
    names: Vec<String>,
    /// Even: stable; odd: being written. Incremented by 2 per update.
    version: AtomicU64,
    tick: AtomicU64,
    t_bits: AtomicU64,
    late: AtomicU64,
    overruns: AtomicU64,
    p99: Vec<AtomicU64>,
}

/// The shared status of a daemon's loop. Cheap to clone; clones share the board.
#[derive(Debug, Clone)]
pub struct StatusBoard {
    board: Arc<Board>,
}

impl StatusBoard {
    /// A board for these phases (in the order `publish` gives their p99s). Allocates here only.
    pub fn new(phases: &[&str]) -> Self {
        StatusBoard {
            board: Arc::new(Board {
                names: phases.iter().map(|s| s.to_string()).collect(),
                version: AtomicU64::new(0),
                tick: AtomicU64::new(0),
                t_bits: AtomicU64::new(0),
                late: AtomicU64::new(0),
                overruns: AtomicU64::new(0),
                p99: phases.iter().map(|_| AtomicU64::new(0)).collect(),
            }),
        }
    }

    /// Stores an update. Atomic stores only: no allocation, no lock, no system call. Call it from
    /// one thread (the loop's).
    pub fn publish(&self, u: &StatusUpdate<'_>) {
        let b = &*self.board;
        let v = b.version.load(Ordering::Relaxed);
        b.version.store(v.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        b.tick.store(u.tick, Ordering::Relaxed);
        b.t_bits.store(u.t_s.to_bits(), Ordering::Relaxed);
        b.late.store(u.late_commands, Ordering::Relaxed);
        b.overruns.store(u.overruns, Ordering::Relaxed);
        for (i, slot) in b.p99.iter().enumerate() {
            slot.store(u.p99_ns.get(i).copied().unwrap_or(0), Ordering::Relaxed);
        }
        b.version.store(v.wrapping_add(2), Ordering::Release);
    }

    /// A consistent copy of the latest update, or `None` before the first.
    pub fn snapshot(&self) -> Option<StatusSnapshot> {
        let b = &*self.board;
        loop {
            let v1 = b.version.load(Ordering::Acquire);
            if v1 == 0 {
                return None;
            }
            if v1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let snap = StatusSnapshot {
                updates: v1 / 2,
                tick: b.tick.load(Ordering::Relaxed),
                t_s: f64::from_bits(b.t_bits.load(Ordering::Relaxed)),
                p99_ns: b
                    .names
                    .iter()
                    .zip(&b.p99)
                    .map(|(n, p)| (n.clone(), p.load(Ordering::Relaxed)))
                    .collect(),
                late_commands: b.late.load(Ordering::Relaxed),
                overruns: b.overruns.load(Ordering::Relaxed),
            };
            fence(Ordering::Acquire);
            if b.version.load(Ordering::Relaxed) == v1 {
                return Some(snap);
            }
        }
    }

    /// The latest update as a `status {...}` line, or `None` before the first.
    pub fn line(&self) -> Option<String> {
        self.snapshot().map(|s| s.line())
    }

    /// Starts a thread that checks the board every `poll` and prints a line to stdout whenever
    /// it changed. Spawn it before pinning the loop thread, so that it does not inherit the loop's
    /// core.
    pub fn spawn_printer(&self, poll: Duration) -> std::io::Result<StatusPrinter> {
        let stop = Arc::new(AtomicBool::new(false));
        let board = self.clone();
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("status".into())
            .spawn(move || {
                let mut printed = 0;
                let print = |printed: &mut u64| {
                    if let Some(s) = board.snapshot()
                        && s.updates != *printed
                    {
                        *printed = s.updates;
                        let mut out = std::io::stdout().lock();
                        let _ = writeln!(out, "{}", s.line());
                        let _ = out.flush();
                    }
                };
                while !flag.load(Ordering::Relaxed) {
                    std::thread::sleep(poll);
                    print(&mut printed);
                }
                print(&mut printed);
            })?;
        Ok(StatusPrinter {
            stop,
            handle: Some(handle),
        })
    }
}

/// The printer thread of a [`StatusBoard`]. [`stop`](Self::stop) it (or drop it) after the loop:
/// it prints the last update if it was not printed yet, and ends.
#[derive(Debug)]
pub struct StatusPrinter {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl StatusPrinter {
    /// Prints the last update (if new) and joins the thread.
    pub fn stop(mut self) {
        self.finish();
    }

    fn finish(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for StatusPrinter {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshots_are_consistent_under_concurrent_updates() {
        let board = StatusBoard::new(&["a", "b"]);
        let writer = board.clone();
        let t = std::thread::spawn(move || {
            for k in 1..=20_000u64 {
                writer.publish(&StatusUpdate {
                    tick: k,
                    t_s: k as f64,
                    p99_ns: &[k, 2 * k],
                    late_commands: 3 * k,
                    overruns: 4 * k,
                });
            }
        });
        let mut seen = 0;
        while seen < 20_000 {
            if let Some(s) = board.snapshot() {
                let k = s.tick;
                assert_eq!(s.t_s, k as f64);
                assert_eq!(s.p99_ns, vec![("a".into(), k), ("b".into(), 2 * k)]);
                assert_eq!((s.late_commands, s.overruns), (3 * k, 4 * k));
                assert!(k >= seen);
                seen = k;
            }
            if t.is_finished() && seen < 20_000 {
                seen = board.snapshot().unwrap().tick;
            }
        }
        t.join().unwrap();
        assert_eq!(board.snapshot().unwrap().updates, 20_000);
    }

    #[test]
    fn the_line_is_json_after_its_prefix() {
        let board = StatusBoard::new(&["y_oneway", "compute"]);
        board.publish(&StatusUpdate {
            tick: 1,
            t_s: 0.001,
            p99_ns: &[5],
            late_commands: 0,
            overruns: 0,
        });
        assert_eq!(
            board.line().unwrap(),
            r#"status {"tick": 1, "t_s": 0.001, "p99_ns": {"y_oneway": 5, "compute": 0}, "late_commands": 0, "overruns": 0}"#
        );
        let json = board.line().unwrap();
        let v: serde_json::Value =
            serde_json::from_str(json.strip_prefix("status ").unwrap()).unwrap();
        assert_eq!(v["p99_ns"]["y_oneway"], 5);
    }

    #[test]
    fn the_printer_stops() {
        let board = StatusBoard::new(&["wake"]);
        let printer = board.spawn_printer(Duration::from_millis(5)).unwrap();
        board.publish(&StatusUpdate {
            tick: 0,
            t_s: 0.0,
            p99_ns: &[1],
            late_commands: 0,
            overruns: 0,
        });
        printer.stop();
    }
}
