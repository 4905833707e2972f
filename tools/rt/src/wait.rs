//! Hybrid waits: sleep until shortly before an instant, then spin.
//!
//! On this VM a thread woken from `clock_nanosleep` runs 20–30 µs after the instant it asked for
//! (the vCPU has to be woken and scheduled). A loop that sleeps *to* its deadline is therefore late
//! by that much on every tick. A loop that sleeps to `deadline − spin_window` and then reads the
//! clock in a busy loop until the deadline wakes within ~0.1 µs of it, at the cost of spinning for
//! `spin_window` (plus whatever the sleep overshot) each tick. The window must be larger than the
//! wake-up latency to hide it, and small enough to leave the core idle most of the period — and,
//! at SCHED_FIFO, to leave the kernel's RT throttle sleep time (see [`crate::affinity`]).
//!
//! ```text
//!                      deadline − spin_window        deadline
//!  ... body ...  sleep ------------|~~ wake-up ~~|spin spin spin|  -> woke ≈ deadline
//!                                   (20–30 µs)
//! ```
//!
//! - [`sleep_then_spin_until`] waits for an instant (the ticker's deadline);
//! - [`SpinWait`] waits for an *event*: it sleeps until shortly before the instant the event is
//!   expected, then spins on a caller-supplied poll closure until the closure returns `Some` or a
//!   deadline passes. The controller's `predict` wait strategy (expected = the plant's deadline plus
//!   the usual one-way latency) and the plant's command wait (deadline = t_k + command_deadline·T)
//!   use it.
//!
//! Neither allocates; both run on any [`Clock`], and so are tested on
//! [`MockClock`](crate::clock::MockClock).

use crate::clock::Clock;

/// Sleeps until `t_ns − spin_window_ns`, then spins on the clock until `now >= t_ns`; returns the
/// first clock reading at or after `t_ns` (the wake-up instant), or the current time when `t_ns`
/// has already passed. `spin_window_ns = 0` is a pure sleep (followed by one check of the clock).
pub fn sleep_then_spin_until<C: Clock + ?Sized>(clock: &C, t_ns: u64, spin_window_ns: u64) -> u64 {
    let now = clock.now_ns();
    if now >= t_ns {
        return now;
    }
    let wake_ns = t_ns.saturating_sub(spin_window_ns);
    if wake_ns > now {
        clock.sleep_until_ns(wake_ns);
    }
    loop {
        let now = clock.now_ns();
        if now >= t_ns {
            return now;
        }
        clock.relax();
    }
}

/// The result of a [`SpinWait::until`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Waited<T> {
    /// What the poll closure returned, or `None` when the deadline passed first.
    pub value: Option<T>,
    /// The clock reading just after the poll that returned the value (or that found the deadline
    /// passed).
    pub at_ns: u64,
    /// How many times the poll closure was called (≥ 1).
    pub polls: u64,
}

/// Sleep until shortly before an expected event, then spin on a poll closure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpinWait {
    spin_window_ns: u64,
}

impl SpinWait {
    /// A wait that wakes `spin_window_ns` before the expected instant to start spinning.
    pub const fn new(spin_window_ns: u64) -> Self {
        SpinWait { spin_window_ns }
    }

    /// The spin window in nanoseconds.
    pub const fn spin_window_ns(&self) -> u64 {
        self.spin_window_ns
    }

    /// Waits for `poll` to return `Some`, expecting that around `expected_ns`, giving up at
    /// `deadline_ns` (`u64::MAX` for no deadline; the closure can still end the wait by returning
    /// `Some`, e.g. on shutdown).
    ///
    /// 1. Poll once: an event that is already there is taken at once, without sleeping.
    /// 2. Sleep until `min(expected − spin_window, deadline)` if that is in the future.
    /// 3. Spin: poll, read the clock; return on `Some`, or with `None` once the clock reads
    ///    `>= deadline_ns` (after one last poll).
    ///
    /// Nothing here allocates; `poll` should not either.
    pub fn until<C, T, F>(
        &self,
        clock: &C,
        expected_ns: u64,
        deadline_ns: u64,
        mut poll: F,
    ) -> Waited<T>
    where
        C: Clock + ?Sized,
        F: FnMut() -> Option<T>,
    {
        let mut polls = 1;
        if let Some(value) = poll() {
            return Waited {
                value: Some(value),
                at_ns: clock.now_ns(),
                polls,
            };
        }
        let wake_ns = expected_ns
            .saturating_sub(self.spin_window_ns)
            .min(deadline_ns);
        if wake_ns > clock.now_ns() {
            clock.sleep_until_ns(wake_ns);
        }
        loop {
            let value = poll();
            polls += 1;
            let now = clock.now_ns();
            if value.is_some() || now >= deadline_ns {
                return Waited {
                    value,
                    at_ns: now,
                    polls,
                };
            }
            clock.relax();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MockClock;

    #[test]
    fn spin_window_hides_the_wake_up_latency() {
        // Sleep wakes 25 µs late; a 50 µs window absorbs it and the spin lands on the deadline.
        let clock = MockClock::new(0)
            .with_sleep_latency(25_000)
            .with_spin_step(10);
        let woke = sleep_then_spin_until(&clock, 1_000_000, 50_000);
        assert_eq!(clock.last_sleep_target_ns(), 950_000);
        assert_eq!(woke, 1_000_000);

        // A pure sleep (window 0) is late by the whole latency.
        let clock = MockClock::new(0).with_sleep_latency(25_000);
        let woke = sleep_then_spin_until(&clock, 1_000_000, 0);
        assert_eq!(clock.last_sleep_target_ns(), 1_000_000);
        assert_eq!(woke - 1_000_000, 25_000);

        // A window smaller than the latency hides only part of it.
        let clock = MockClock::new(0).with_sleep_latency(25_000);
        let woke = sleep_then_spin_until(&clock, 1_000_000, 10_000);
        assert_eq!(woke - 1_000_000, 15_000);
    }

    #[test]
    fn a_passed_instant_returns_at_once_without_sleeping() {
        let clock = MockClock::new(5_000);
        assert_eq!(sleep_then_spin_until(&clock, 4_000, 1_000), 5_000);
        assert_eq!(clock.sleeps(), 0);
        // A window wider than the whole wait: no sleep, spin from now.
        let clock = MockClock::new(0).with_spin_step(100);
        assert_eq!(sleep_then_spin_until(&clock, 1_000, 5_000), 1_000);
        assert_eq!(clock.sleeps(), 0);
    }

    #[test]
    fn spin_wait_takes_the_event_shortly_after_it_arrives() {
        let clock = MockClock::new(0)
            .with_sleep_latency(20_000)
            .with_spin_step(100);
        let arrives = 1_030_000;
        let w = SpinWait::new(50_000).until(&clock, 1_025_000, 1_500_000, || {
            (clock.now_ns() >= arrives).then_some(42u32)
        });
        assert_eq!(w.value, Some(42));
        assert_eq!(clock.last_sleep_target_ns(), 975_000);
        assert!(w.at_ns >= arrives && w.at_ns < arrives + 100, "{}", w.at_ns);
        assert!(w.polls > 2);
    }

    #[test]
    fn spin_wait_gives_up_at_the_deadline() {
        let clock = MockClock::new(0).with_spin_step(1_000);
        let w: Waited<()> = SpinWait::new(10_000).until(&clock, 100_000, 150_000, || None);
        assert_eq!(w.value, None);
        assert!(w.at_ns >= 150_000 && w.at_ns < 151_000, "{}", w.at_ns);
        // Expected after the deadline: the sleep is cut at the deadline.
        let clock = MockClock::new(0).with_spin_step(1_000);
        let w: Waited<()> = SpinWait::new(10_000).until(&clock, 900_000, 150_000, || None);
        assert_eq!(clock.last_sleep_target_ns(), 150_000);
        assert_eq!(w.value, None);
        assert_eq!(w.at_ns, 150_000);
        assert_eq!(
            w.polls, 2,
            "one poll before the sleep, one last poll after it"
        );
    }

    #[test]
    fn spin_wait_does_not_sleep_when_the_event_is_already_there() {
        let clock = MockClock::new(0);
        let w = SpinWait::new(10_000).until(&clock, 1_000_000, u64::MAX, || Some("y"));
        assert_eq!((w.value, w.at_ns, w.polls), (Some("y"), 0, 1));
        assert_eq!(clock.sleeps(), 0);
    }
}
