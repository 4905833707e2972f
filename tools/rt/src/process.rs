//! Facts about the running process that a daemon reports — its CPU time ([`cpu_times`], from
//! `getrusage`) and a random 64-bit id ([`random_u64`], from `/dev/urandom`) such as the plant's
//! `run_id` — and one per-thread setting every loop thread wants: [`set_timer_slack_ns`].
//!
//! **Timer slack.** Linux lets the expiry of a normal (SCHED_OTHER) thread's sleep slip by up to
//! its timer slack, 50 µs by default, so that wake-ups can be coalesced. A loop that sleeps until
//! `deadline − spin_window` then wakes up to 50 µs later than the VM's wake-up cost alone, which
//! eats a 50 µs spin window whole. A loop thread sets its slack to 1 ns before it starts
//! (SCHED_FIFO threads have no slack anyway).
//!
//! ```
//! let before = fuzzloop_rt::process::cpu_times();
//! let id = fuzzloop_rt::process::random_u64();
//! assert_ne!(id, fuzzloop_rt::process::random_u64());
//! assert!(before.user >= 0.0 && before.system >= 0.0);
//! ```

use serde::{Deserialize, Serialize};
use std::io::Read;

/// CPU time used by the whole process so far (all threads), in seconds: the report's `cpu_s`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CpuTimes {
    /// Time spent in user mode.
    pub user: f64,
    /// Time spent in the kernel on the process's behalf.
    pub system: f64,
}

impl CpuTimes {
    /// user + system.
    pub fn total(&self) -> f64 {
        self.user + self.system
    }

    /// The CPU used between `earlier` and `self` as a percentage of `wall_s` seconds of one core
    /// (0 when `wall_s` is not positive).
    pub fn percent_since(&self, earlier: &CpuTimes, wall_s: f64) -> f64 {
        if wall_s > 0.0 {
            100.0 * (self.total() - earlier.total()) / wall_s
        } else {
            0.0
        }
    }
}

fn timeval_s(tv: &libc::timeval) -> f64 {
    tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6
}

/// `getrusage(RUSAGE_SELF)`: the CPU time of every thread of this process so far. Zero if the
/// call fails (it cannot, for `RUSAGE_SELF`).
pub fn cpu_times() -> CpuTimes {
    // SAFETY: a zeroed rusage is a valid out-value; RUSAGE_SELF is always valid.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    if rc != 0 {
        return CpuTimes::default();
    }
    CpuTimes {
        user: timeval_s(&ru.ru_utime),
        system: timeval_s(&ru.ru_stime),
    }
}

/// Page faults of the calling thread so far (`getrusage(RUSAGE_THREAD)`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PageFaults {
    /// Minor faults: a page mapped without I/O (first touch, copy-on-write, a write-protected
    /// page after writeback).
    pub minor: u64,
    /// Major faults: a page read from disk.
    pub major: u64,
}

impl PageFaults {
    /// The faults since `earlier`.
    pub fn since(self, earlier: PageFaults) -> PageFaults {
        PageFaults {
            minor: self.minor.saturating_sub(earlier.minor),
            major: self.major.saturating_sub(earlier.major),
        }
    }
}

/// The calling thread's page faults so far; zero if the call fails.
pub fn thread_page_faults() -> PageFaults {
    // SAFETY: a zeroed rusage is a valid out-value; RUSAGE_THREAD is valid on Linux.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    if rc != 0 {
        return PageFaults::default();
    }
    PageFaults {
        minor: ru.ru_minflt as u64,
        major: ru.ru_majflt as u64,
    }
}

/// Sets the calling thread's timer slack (`prctl(PR_SET_TIMERSLACK)`) to `ns` (at least 1; 0 would
/// mean "the default"). Returns the refusal as text when the kernel refuses.
pub fn set_timer_slack_ns(ns: u64) -> Result<(), String> {
    let ns = ns.max(1) as libc::c_ulong;
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument; the others are ignored.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns, 0, 0, 0) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "timer slack {ns} ns refused: {}",
            std::io::Error::last_os_error()
        ))
    }
}

/// The calling thread's timer slack in ns (`prctl(PR_GET_TIMERSLACK)`).
pub fn timer_slack_ns() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK takes no argument and returns the slack.
    let rc = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    u64::try_from(rc).unwrap_or(0)
}

/// A random u64 from `/dev/urandom`; should that fail, a hash of the time, the process id and
/// std's per-process random hasher keys (still different per process and per call).
pub fn random_u64() -> u64 {
    let mut buf = [0u8; 8];
    if std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .is_ok()
    {
        return u64::from_ne_bytes(buf);
    }
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(crate::clock::monotonic_ns());
    h.write_u32(std::process::id());
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_grows_with_work() {
        let a = cpu_times();
        let mut x = 0u64;
        let t0 = crate::clock::monotonic_ns();
        while crate::clock::monotonic_ns() - t0 < 50_000_000 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            std::hint::black_box(x);
        }
        let b = cpu_times();
        assert!(b.total() > a.total(), "{a:?} {b:?}");
        let pct = b.percent_since(&a, 0.05);
        assert!(pct > 0.0, "{pct}");
        assert_eq!(b.percent_since(&a, 0.0), 0.0);
    }

    #[test]
    fn timer_slack_is_set_per_thread() {
        std::thread::spawn(|| {
            let before = timer_slack_ns();
            set_timer_slack_ns(1).unwrap();
            assert_eq!(timer_slack_ns(), 1);
            set_timer_slack_ns(0).unwrap();
            assert_eq!(timer_slack_ns(), 1, "0 is raised to 1");
            set_timer_slack_ns(before).unwrap();
            assert_eq!(timer_slack_ns(), before.max(1));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn serialises_as_user_and_system() {
        let t = CpuTimes {
            user: 1.5,
            system: 0.25,
        };
        assert_eq!(
            serde_json::to_string(&t).unwrap(),
            r#"{"user":1.5,"system":0.25}"#
        );
    }
}
