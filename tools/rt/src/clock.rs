//! The time source of a loop: a [`Clock`] trait, the real [`MonotonicClock`], and a [`MockClock`]
//! for tests.
//!
//! Every instant in fuzzloop is a `u64` count of nanoseconds of `CLOCK_MONOTONIC`. Both daemons read
//! the same kernel clock, so a timestamp written into a sample by the plant ([`monotonic_ns`]) can be
//! subtracted from the controller's receive time to get a one-way latency. `CLOCK_MONOTONIC` is not
//! moved by NTP steps or `date`, so deadlines on it do not jump.
//!
//! [`MonotonicClock::sleep_until_ns`] sleeps with `clock_nanosleep(TIMER_ABSTIME)`, to an absolute
//! instant, so that a signal that interrupts the sleep (`EINTR`) is answered by sleeping again to the
//! same instant, and time spent between computing the deadline and calling the kernel is not added
//! to the sleep.
//!
//! [`MockClock`] is time that only moves when told: `sleep_until_ns` jumps straight to its target
//! (plus a configurable wake-up latency, to play the VM's 20–30 µs), [`MockClock::advance`] plays a
//! slow tick body, and [`Clock::relax`] — called once per turn of every spin loop in this crate —
//! moves it on by a small step so that spinning ends. Tests of the ticker and the waits run on it
//! and never depend on how fast the machine is.
//!
//! ```
//! use fuzzloop_rt::clock::{Clock, MockClock};
//!
//! let clock = MockClock::new(1_000);
//! clock.advance(500); // a tick body that took 500 ns
//! clock.sleep_until_ns(10_000);
//! assert_eq!(clock.now_ns(), 10_000);
//! ```

use std::sync::atomic::{AtomicU64, Ordering};

/// A source of monotonic nanoseconds that can also sleep to an absolute instant.
///
/// Implementations must be monotonic: `now_ns` never goes backwards.
pub trait Clock {
    /// The current instant, in nanoseconds.
    fn now_ns(&self) -> u64;

    /// Sleeps until `now_ns() >= t_ns` as far as the implementation can promise; returns at once if
    /// `t_ns` has passed. A real sleep may wake late (the scheduler's wake-up latency), never early
    /// by more than the clock's resolution.
    fn sleep_until_ns(&self, t_ns: u64);

    /// Called once per turn of a busy-wait loop. The real clock hints the CPU that it is spinning
    /// ([`std::hint::spin_loop`]); [`MockClock`] moves time on by its spin step so that a spin
    /// on mock time ends.
    fn relax(&self) {
        std::hint::spin_loop();
    }
}

/// Nanoseconds from a `timespec`, saturating (a negative or overflowing value cannot come from
/// `CLOCK_MONOTONIC`, but this must not panic).
fn timespec_ns(ts: &libc::timespec) -> u64 {
    let secs = u64::try_from(ts.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(ts.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

/// The current `CLOCK_MONOTONIC` time in nanoseconds: the timestamp written into samples.
///
/// This is a vDSO call (no system call), about 20–40 ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux, so the
    // call cannot fail (if it did, ts would stay zero and we would return 0, never UB).
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    timespec_ns(&ts)
}

/// A [`Duration`](std::time::Duration) in nanoseconds (saturating at `u64::MAX`, some 584 years),
/// for the config's `run.period` and `loop.spin_window`.
pub fn duration_ns(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// The kernel's `CLOCK_MONOTONIC`: the clock both daemons run on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The real clock.
    pub fn new() -> Self {
        MonotonicClock
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    /// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, retried on `EINTR` (a signal such as the
    /// SIGTERM that asks for shutdown interrupts it; the caller sees the flag at its next check).
    fn sleep_until_ns(&self, t_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (t_ns / 1_000_000_000).min(libc::time_t::MAX as u64) as libc::time_t,
            tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with
            // TIMER_ABSTIME. clock_nanosleep returns the error number rather than setting errno.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                // 0, or EINVAL for a value the kernel refuses: in both cases sleeping again would
                // not help, and the caller's spin (if any) still ends on now() >= deadline.
                return;
            }
        }
    }
}

/// Time for tests: it moves only when slept on, advanced, or spun on.
///
/// Interior mutability with atomics, so a `&MockClock` can be shared with a poll closure (or another
/// thread) while a loop sleeps on it.
#[derive(Debug)]
pub struct MockClock {
    now: AtomicU64,
    sleep_latency: AtomicU64,
    spin_step: AtomicU64,
    sleeps: AtomicU64,
    last_sleep_target: AtomicU64,
}

impl MockClock {
    /// A mock clock that reads `start_ns`, wakes from sleeps exactly on time, and moves 10 ns per
    /// turn of a spin loop.
    pub fn new(start_ns: u64) -> Self {
        MockClock {
            now: AtomicU64::new(start_ns),
            sleep_latency: AtomicU64::new(0),
            spin_step: AtomicU64::new(10),
            sleeps: AtomicU64::new(0),
            last_sleep_target: AtomicU64::new(0),
        }
    }

    /// Builder: every sleep wakes `ns` after its target, as a real scheduler's wake-up does.
    pub fn with_sleep_latency(self, ns: u64) -> Self {
        self.sleep_latency.store(ns, Ordering::Relaxed);
        self
    }

    /// Builder: how far one turn of a spin loop ([`Clock::relax`]) moves time. At least 1, so that
    /// every spin ends.
    pub fn with_spin_step(self, ns: u64) -> Self {
        self.spin_step.store(ns.max(1), Ordering::Relaxed);
        self
    }

    /// Moves time on by `ns`: a tick body that takes `ns` to run.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }

    /// Sets the time to `t_ns` if that is later than now (a mock clock stays monotonic).
    pub fn set_ns(&self, t_ns: u64) {
        self.now.fetch_max(t_ns, Ordering::SeqCst);
    }

    /// How many times `sleep_until_ns` was called with a target in the future.
    pub fn sleeps(&self) -> u64 {
        self.sleeps.load(Ordering::SeqCst)
    }

    /// The target of the last sleep that slept (0 before any).
    pub fn last_sleep_target_ns(&self) -> u64 {
        self.last_sleep_target.load(Ordering::SeqCst)
    }
}

impl Clock for MockClock {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::SeqCst)
    }

    /// Jumps to `t_ns` plus the sleep latency; a target in the past returns at once, as
    /// `clock_nanosleep` does, and is not counted as a sleep.
    fn sleep_until_ns(&self, t_ns: u64) {
        if t_ns <= self.now_ns() {
            return;
        }
        self.sleeps.fetch_add(1, Ordering::SeqCst);
        self.last_sleep_target.store(t_ns, Ordering::SeqCst);
        let latency = self.sleep_latency.load(Ordering::Relaxed);
        self.set_ns(t_ns.saturating_add(latency));
    }

    fn relax(&self) {
        self.advance(self.spin_step.load(Ordering::Relaxed));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_does_not_go_back_and_sleeps_to_its_target() {
        let clock = MonotonicClock::new();
        let a = clock.now_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        let target = b + 200_000;
        clock.sleep_until_ns(target);
        // An absolute sleep may wake late but never before its target.
        assert!(clock.now_ns() >= target);
        // A target in the past returns at once (no assertion on how fast: only that it returns).
        clock.sleep_until_ns(a);
    }

    #[test]
    fn mock_clock_jumps_and_counts_sleeps() {
        let clock = MockClock::new(100).with_sleep_latency(25);
        clock.advance(50);
        assert_eq!(clock.now_ns(), 150);
        clock.sleep_until_ns(1_000);
        assert_eq!(clock.now_ns(), 1_025);
        assert_eq!(clock.sleeps(), 1);
        assert_eq!(clock.last_sleep_target_ns(), 1_000);
        // The past: no sleep, no movement.
        clock.sleep_until_ns(500);
        assert_eq!(clock.now_ns(), 1_025);
        assert_eq!(clock.sleeps(), 1);
        // set_ns never goes backwards.
        clock.set_ns(10);
        assert_eq!(clock.now_ns(), 1_025);
    }

    #[test]
    fn durations_convert_to_nanoseconds() {
        use std::time::Duration;
        assert_eq!(duration_ns(Duration::from_micros(50)), 50_000);
        assert_eq!(duration_ns(Duration::MAX), u64::MAX);
    }

    #[test]
    fn mock_clock_relax_moves_by_the_spin_step() {
        let clock = MockClock::new(0).with_spin_step(0);
        clock.relax();
        assert_eq!(clock.now_ns(), 1, "a zero step is raised to 1 so spins end");
        let clock = MockClock::new(0).with_spin_step(7);
        clock.relax();
        clock.relax();
        assert_eq!(clock.now_ns(), 14);
    }
}
