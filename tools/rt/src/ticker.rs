//! A drift-free periodic ticker with a named overrun policy.
//!
//! The deadline of tick k is `start + k·T`, computed from the start and the index, never as
//! `previous wake-up + T`. A ticker that adds the period to the time it woke accumulates every
//! wake-up delay (20–30 µs per tick on this VM, 2–3 % of a 1 ms period) and its clock runs slow
//! against the plant's model time; this one stays on the grid forever, and a late wake-up only
//! makes *that* tick late.
//!
//! [`Ticker::wait`] waits for the next deadline with the hybrid sleep-then-spin of
//! [`crate::wait::sleep_then_spin_until`] and returns a [`Tick`]: the grid index k, the deadline,
//! the instant the wait returned, and how many grid points were skipped since the previous tick.
//!
//! # Overruns
//!
//! A tick body that runs past one or more later deadlines has *overrun* them. [`OverrunPolicy`]
//! decides what the ticker does about the deadlines that have already passed when `wait` is called.
//! In the diagrams T = 10 ms, every body takes 2 ms except tick 1's, which takes 25 ms (2.5
//! periods) and calls `wait` at 35 ms, when the deadlines at 20 and 30 ms have passed:
//!
//! ```text
//! t (ms) 0         10        20        30        40        50
//! grid   |         |         |         |         |         |
//! k      0         1         2         3         4         5
//! ```
//!
//! [`OverrunPolicy::Skip`] (the default, and the plant's): the passed deadlines are skipped. The next
//! tick is the next grid point in the future, and its [`Tick::skipped`] says how many grid points had
//! no tick, so that the plant integrates the whole elapsed time, (skipped + 1)·T. The grid is kept:
//! tick 4 is at 40 ms, not at 35 + 10 ms.
//!
//! ```text
//! body   ##        #########################     ##        ##
//! Skip   0         1                             4         5
//!                                           ^ wait() at 35: 20 and 30 skipped,
//!                                             tick 4 at 40 with skipped = 2
//! ```
//!
//! [`OverrunPolicy::Burst`]: every passed deadline still gets its tick, fired at once and late, one
//! per call, until the ticker has caught up with the grid; then it sleeps again. No index is lost
//! (`skipped` is always 0), at the price of ticks that come in a burst.
//!
//! ```text
//! body   ##        ############################# ##        ##
//! Burst  0         1                        2 3  4         5
//!                                           ^ tick 2 at 35 (15 ms late), tick 3 at 37 (7 ms
//!                                             late), tick 4 at 40 on time
//! ```
//!
//! | policy | ticks (k @ ms)                  | skipped of tick 4 | overruns |
//! |--------|---------------------------------|-------------------|----------|
//! | Skip   | 0@0, 1@10, 4@40, 5@50           | 2                 | 2        |
//! | Burst  | 0@0, 1@10, 2@35, 3@37, 4@40, 5@50 | 0               | 2        |
//!
//! Under both policies [`Ticker::overruns`] counts the deadlines that had already passed when
//! `wait` was called for them: 2 here. A tick that is merely woken late by the scheduler (it was
//! waited for in time) is not an overrun; its lateness is [`Tick::lateness_ns`], which the plant
//! records as the `wake` latency phase.
//!
//! With [`Ticker::with_late_tolerance`], `Skip` fires the most recent passed deadline late instead of
//! skipping it when it passed no more than the tolerance ago: a body that overran by 3 µs then costs
//! a late tick instead of a lost period. The default tolerance is 0 (every passed deadline is
//! skipped).
//!
//! # Example
//!
//! ```
//! use fuzzloop_rt::clock::{Clock, MockClock};
//! use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};
//!
//! let clock = MockClock::new(0);
//! let mut ticker = Ticker::new(0, 10, OverrunPolicy::Skip).unwrap();
//! assert_eq!(ticker.wait(&clock, 0).index, 0);
//! clock.advance(25); // the body of tick 0 takes 2.5 periods
//! let tick = ticker.wait(&clock, 0);
//! assert_eq!((tick.index, tick.deadline_ns, tick.skipped), (3, 30, 2));
//! assert_eq!(ticker.overruns(), 2);
//! ```

use crate::clock::Clock;
use crate::error::RtError;
use crate::wait::sleep_then_spin_until;

/// What the ticker does with deadlines that passed while the tick body was still running. See the
/// [module docs](self) for timing diagrams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OverrunPolicy {
    /// Skip the passed deadlines; the next tick is the next grid point in the future, and
    /// [`Tick::skipped`] says how many grid points were skipped. The plant's policy.
    #[default]
    Skip,
    /// Fire every passed deadline, late and at once, one per `wait`, until caught up with the grid.
    Burst,
}

/// One tick of a [`Ticker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The grid index k: this tick's deadline is `start + k·T`.
    pub index: u64,
    /// The deadline `start + k·T`, in clock nanoseconds.
    pub deadline_ns: u64,
    /// The clock reading when the wait returned (≥ `deadline_ns`).
    pub woke_ns: u64,
    /// How many grid points before this one had no tick (always 0 under
    /// [`OverrunPolicy::Burst`]): the grid points `index − skipped .. index` were skipped.
    pub skipped: u64,
    /// The deadline had already passed when `wait` was called (an overrun tick fired late).
    pub overran: bool,
}

impl Tick {
    /// How late the tick started: `woke − deadline`, the `wake` latency phase.
    pub fn lateness_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.deadline_ns)
    }

    /// The number of periods since the previous tick's deadline: `skipped + 1` (the first tick of
    /// a ticker counts from the grid point before its index).
    pub fn periods_elapsed(&self) -> u64 {
        self.skipped + 1
    }
}

/// A drift-free periodic ticker: deadline k = start + k·T.
#[derive(Debug, Clone)]
pub struct Ticker {
    start_ns: u64,
    period_ns: u64,
    policy: OverrunPolicy,
    late_tolerance_ns: u64,
    /// The index of the next grid point that has not been ticked or skipped.
    next: u64,
    ticks: u64,
    overruns: u64,
    skipped: u64,
}

impl Ticker {
    /// A ticker whose tick 0 is at `start_ns` and whose period is `period_ns`.
    ///
    /// Choose `start_ns` slightly in the future (e.g. now + a few periods) so that the first tick
    /// is not already late.
    pub fn new(start_ns: u64, period_ns: u64, policy: OverrunPolicy) -> Result<Self, RtError> {
        if period_ns == 0 {
            return Err(RtError::ZeroPeriod);
        }
        Ok(Ticker {
            start_ns,
            period_ns,
            policy,
            late_tolerance_ns: 0,
            next: 0,
            ticks: 0,
            overruns: 0,
            skipped: 0,
        })
    }

    /// Builder: under [`OverrunPolicy::Skip`], a deadline that passed at most `ns` before `wait`
    /// was called is fired late rather than skipped. No effect under `Burst`.
    pub fn with_late_tolerance(mut self, ns: u64) -> Self {
        self.late_tolerance_ns = ns;
        self
    }

    /// The instant of tick 0.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// The period T in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The overrun policy.
    pub fn policy(&self) -> OverrunPolicy {
        self.policy
    }

    /// The deadline of grid point k, `start + k·T` (saturating at `u64::MAX`, some 584 years of
    /// nanoseconds).
    pub fn deadline_ns(&self, k: u64) -> u64 {
        self.start_ns
            .saturating_add(k.saturating_mul(self.period_ns))
    }

    /// The index of the next grid point that has been neither ticked nor skipped.
    pub fn next_index(&self) -> u64 {
        self.next
    }

    /// How many ticks `wait` has returned.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// How many deadlines had already passed when `wait` was called for them (skipped under
    /// `Skip`, fired late under `Burst`). This is the report's `overruns`.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// How many grid points were skipped in all (always 0 under `Burst`).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Decides the next tick as if `wait` were called at `now_ns`, and commits it: returns
    /// `(index, skipped, overran)`. The tick's deadline is [`deadline_ns(index)`](Self::deadline_ns);
    /// it is in the future unless `overran`. `wait` is this plus the wait itself.
    pub fn plan(&mut self, now_ns: u64) -> (u64, u64, bool) {
        let k = self.next;
        let (index, overran) = if self.deadline_ns(k) >= now_ns {
            (k, false)
        } else {
            // The largest j with start + j·T < now: the most recent passed grid point.
            let last_passed = (now_ns - 1 - self.start_ns) / self.period_ns;
            let passed = last_passed - k + 1;
            match self.policy {
                OverrunPolicy::Burst => {
                    self.overruns += 1;
                    (k, true)
                }
                OverrunPolicy::Skip => {
                    self.overruns += passed;
                    if now_ns - self.deadline_ns(last_passed) <= self.late_tolerance_ns {
                        (last_passed, true)
                    } else {
                        (last_passed + 1, false)
                    }
                }
            }
        };
        let skipped = index - k;
        self.skipped += skipped;
        self.next = index + 1;
        self.ticks += 1;
        (index, skipped, overran)
    }

    /// Waits for the next tick under the overrun policy and returns it.
    ///
    /// The wait sleeps until `deadline − spin_window_ns` and spins on the clock until the deadline
    /// (`spin_window_ns = 0`: a pure sleep). An overrun tick returns at once.
    pub fn wait<C: Clock + ?Sized>(&mut self, clock: &C, spin_window_ns: u64) -> Tick {
        let now = clock.now_ns();
        let (index, skipped, overran) = self.plan(now);
        let deadline_ns = self.deadline_ns(index);
        let woke_ns = if overran {
            now
        } else {
            sleep_then_spin_until(clock, deadline_ns, spin_window_ns)
        };
        Tick {
            index,
            deadline_ns,
            woke_ns,
            skipped,
            overran,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MockClock;
    use crate::latency::LatencyHistogram;

    const T: u64 = 1_000_000;

    /// A small deterministic generator (xorshift), so the body times vary without a rand crate.
    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn deadlines_stay_on_the_grid_over_100k_ticks() {
        // Every sleep wakes 25 µs late and bodies take 0–90 % of the period: a `now + T` ticker
        // would have drifted by 100k × (25 µs + body) by the end. Period 1 ms + 3 ns, so that any
        // rounding would show too.
        let period = T + 3;
        let start = 5_000_000;
        let clock = MockClock::new(0).with_sleep_latency(25_000);
        let mut ticker = Ticker::new(start, period, OverrunPolicy::Skip).unwrap();
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        for k in 0..100_000u64 {
            let tick = ticker.wait(&clock, 0);
            assert_eq!(tick.index, k);
            assert_eq!(tick.deadline_ns, start + k * period);
            assert_eq!(tick.lateness_ns(), 25_000);
            assert_eq!(tick.skipped, 0);
            assert!(!tick.overran);
            clock.advance(xorshift(&mut rng) % (period * 9 / 10 - 25_000));
        }
        assert_eq!(ticker.ticks(), 100_000);
        assert_eq!(ticker.overruns(), 0);
        assert_eq!(ticker.deadline_ns(100_000), start + 100_000 * period);
    }

    #[test]
    fn spin_window_puts_the_wake_up_on_the_deadline() {
        let clock = MockClock::new(0)
            .with_sleep_latency(25_000)
            .with_spin_step(50);
        let mut ticker = Ticker::new(T, T, OverrunPolicy::Skip).unwrap();
        for k in 1..=1_000u64 {
            let tick = ticker.wait(&clock, 50_000);
            assert_eq!((tick.index, tick.deadline_ns), (k - 1, k * T));
            assert_eq!(tick.lateness_ns(), 0, "tick {k}");
            assert_eq!(clock.last_sleep_target_ns(), k * T - 50_000);
            clock.advance(300_000);
        }
    }

    /// The module docs' scenario: T = 10, bodies 2, tick 1's body 25 (2.5 periods).
    fn overrun_scenario(policy: OverrunPolicy) -> (Vec<Tick>, Ticker) {
        let clock = MockClock::new(0);
        let mut ticker = Ticker::new(0, 10, policy).unwrap();
        let mut ticks = Vec::new();
        while ticks.len() < 10 {
            let tick = ticker.wait(&clock, 0);
            ticks.push(tick);
            clock.advance(if tick.index == 1 { 25 } else { 2 });
            if tick.index >= 5 {
                break;
            }
        }
        (ticks, ticker)
    }

    fn summary(ticks: &[Tick]) -> Vec<(u64, u64, u64, u64, bool)> {
        ticks
            .iter()
            .map(|t| (t.index, t.woke_ns, t.lateness_ns(), t.skipped, t.overran))
            .collect()
    }

    #[test]
    fn skip_policy_skips_the_overrun_deadlines() {
        let (ticks, ticker) = overrun_scenario(OverrunPolicy::Skip);
        assert_eq!(
            summary(&ticks),
            vec![
                (0, 0, 0, 0, false),
                (1, 10, 0, 0, false),
                (4, 40, 0, 2, false),
                (5, 50, 0, 0, false),
            ]
        );
        assert_eq!(ticks[2].periods_elapsed(), 3);
        assert_eq!(ticker.overruns(), 2);
        assert_eq!(ticker.skipped(), 2);
        assert_eq!(ticker.ticks(), 4);
    }

    #[test]
    fn burst_policy_fires_the_overrun_deadlines_late() {
        let (ticks, ticker) = overrun_scenario(OverrunPolicy::Burst);
        assert_eq!(
            summary(&ticks),
            vec![
                (0, 0, 0, 0, false),
                (1, 10, 0, 0, false),
                (2, 35, 15, 0, true),
                (3, 37, 7, 0, true),
                (4, 40, 0, 0, false),
                (5, 50, 0, 0, false),
            ]
        );
        assert_eq!(ticker.overruns(), 2);
        assert_eq!(ticker.skipped(), 0);
    }

    #[test]
    fn overrun_lateness_is_recorded() {
        let (ticks, ticker) = overrun_scenario(OverrunPolicy::Burst);
        let mut wake = LatencyHistogram::new(1_000).unwrap();
        for t in &ticks {
            wake.record(t.lateness_ns());
        }
        let p = wake.percentiles();
        assert_eq!(p.count, 6);
        assert_eq!(p.max, 15);
        // Four on-time ticks (lateness 0, recorded as 1 ns), then 7 and 15.
        assert_eq!(p.p50, 1);
        assert_eq!(wake.zeros(), 4);
        assert_eq!(ticker.overruns(), 2);
    }

    #[test]
    fn skip_with_tolerance_fires_a_barely_passed_deadline() {
        let clock = MockClock::new(0);
        let mut ticker = Ticker::new(0, 10, OverrunPolicy::Skip)
            .unwrap()
            .with_late_tolerance(3);
        ticker.wait(&clock, 0);
        clock.advance(22); // tick 0 overran 10 and 20; 20 passed 2 ago, within the tolerance
        let tick = ticker.wait(&clock, 0);
        assert_eq!(
            (tick.index, tick.skipped, tick.overran, tick.lateness_ns()),
            (2, 1, true, 2)
        );
        assert_eq!(ticker.overruns(), 2);
        clock.advance(14); // tick 2's body ends at 36: 30 passed 6 ago, beyond the tolerance
        let tick = ticker.wait(&clock, 0);
        assert_eq!(
            (tick.index, tick.woke_ns, tick.skipped, tick.overran),
            (4, 40, 1, false)
        );
        assert_eq!(ticker.overruns(), 3);
    }

    #[test]
    fn a_deadline_exactly_now_is_on_time_and_zero_period_is_refused() {
        let clock = MockClock::new(100);
        let mut ticker = Ticker::new(100, 10, OverrunPolicy::Skip).unwrap();
        let tick = ticker.wait(&clock, 0);
        assert_eq!(
            (tick.index, tick.lateness_ns(), tick.overran),
            (0, 0, false)
        );
        clock.advance(10);
        let tick = ticker.wait(&clock, 0);
        assert_eq!((tick.index, tick.overran, ticker.overruns()), (1, false, 0));
        assert!(matches!(
            Ticker::new(0, 0, OverrunPolicy::Skip),
            Err(RtError::ZeroPeriod)
        ));
    }

    #[test]
    fn a_ticker_started_late_skips_to_the_grid() {
        // Started 3.5 periods in the past: ticks 0..=3 have passed and are skipped.
        let clock = MockClock::new(35);
        let mut ticker = Ticker::new(0, 10, OverrunPolicy::Skip).unwrap();
        let tick = ticker.wait(&clock, 0);
        assert_eq!((tick.index, tick.deadline_ns, tick.skipped), (4, 40, 4));
    }
}
