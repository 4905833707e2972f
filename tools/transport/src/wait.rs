//! The three wait strategies of `contract.md`, written once over any transport's non-blocking
//! receive and blocking wait.
//!
//! ```text
//!                       expected − spin_window     expected               deadline
//!  spin      poll poll poll poll poll poll poll poll poll poll poll poll ... |  (100 % CPU)
//!  predict   poll, sleep ----------------|~wake~| poll poll poll poll ...   |  (spins ≈ window)
//!  blocking  poll, block in the transport (iceoryx2 listener / socket read) ... | (no spin)
//! ```
//!
//! - `spin`: poll until a sample comes or the deadline passes. Lowest latency, one core busy.
//! - `predict`: poll once; sleep until `expected − spin_window` (the VM's 20–30 µs wake-up hides
//!   inside the window); then poll until the sample or the deadline
//!   ([`fuzzloop_rt::wait::SpinWait`]). The controller's `expected` is the previous sample's
//!   deadline + T: the plant's next publish instant.
//! - `blocking`: poll; block in the transport until it signals or a slice of at most
//!   [`WaitPlan::max_block_ns`] passes; poll again; until the deadline. Low CPU, and every sample
//!   pays the wake-up.
//!
//! Every strategy returns at the deadline with `value: None` when nothing came, so the caller can
//! check its shutdown flag and its peer, and wait again.

use std::time::Duration;

use fuzzloop_rt::clock::Clock;
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::wait::SpinWait;

use crate::TransportError;

/// How to wait: the strategy and its two figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitPlan {
    /// `spin`, `predict` or `blocking`.
    pub strategy: WaitStrategy,
    /// `predict`: how long before the expected instant the sleep ends and the spin begins.
    pub spin_window_ns: u64,
    /// `blocking`: the longest single block in the transport (so a long wait still returns to
    /// the poll regularly). Default 100 ms.
    pub max_block_ns: u64,
}

impl WaitPlan {
    /// A plan with `strategy`, the config's `loop.spin_window`, and 100 ms blocking slices.
    pub fn new(strategy: WaitStrategy, spin_window: Duration) -> Self {
        WaitPlan {
            strategy,
            spin_window_ns: fuzzloop_rt::clock::duration_ns(spin_window),
            max_block_ns: 100_000_000,
        }
    }
}

/// The result of a wait.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received<T> {
    /// The sample, or `None` when the deadline passed first.
    pub value: Option<T>,
    /// The clock reading just after the receive that returned the sample (the receive
    /// timestamp of the latency phases), or when the deadline was found passed.
    pub at_ns: u64,
}

/// Waits on `x` for one sample with `plan`'s strategy: `receive` is the transport's non-blocking
/// receive, `block` its blocking wait (with a timeout). `expected_ns` is when the sample is
/// expected (used by `predict`), `deadline_ns` when to give up (`u64::MAX`: never; the caller
/// should then pass a finite deadline and loop, to stay responsive to shutdown).
///
/// A sample that is already queued is returned at once by every strategy. An error from the
/// transport ends the wait and is returned.
pub fn receive<X, T, C, R, B>(
    x: &mut X,
    clock: &C,
    plan: &WaitPlan,
    expected_ns: u64,
    deadline_ns: u64,
    mut receive: R,
    mut block: B,
) -> Result<Received<T>, TransportError>
where
    X: ?Sized,
    C: Clock + ?Sized,
    R: FnMut(&mut X) -> Result<Option<T>, TransportError>,
    B: FnMut(&mut X, Duration) -> Result<(), TransportError>,
{
    match plan.strategy {
        WaitStrategy::Spin | WaitStrategy::Predict => {
            let (window, expected) = if plan.strategy == WaitStrategy::Spin {
                // Expected "at 0": the sleep target is in the past, so the wait only spins.
                (0, 0)
            } else {
                (plan.spin_window_ns, expected_ns)
            };
            let waited =
                SpinWait::new(window).until(clock, expected, deadline_ns, || match receive(x) {
                    Ok(Some(v)) => Some(Ok(v)),
                    Ok(None) => None,
                    Err(e) => Some(Err(e)),
                });
            match waited.value {
                Some(Ok(v)) => Ok(Received {
                    value: Some(v),
                    at_ns: waited.at_ns,
                }),
                Some(Err(e)) => Err(e),
                None => Ok(Received {
                    value: None,
                    at_ns: waited.at_ns,
                }),
            }
        }
        WaitStrategy::Blocking => loop {
            if let Some(v) = receive(x)? {
                return Ok(Received {
                    value: Some(v),
                    at_ns: clock.now_ns(),
                });
            }
            let now = clock.now_ns();
            if now >= deadline_ns {
                return Ok(Received {
                    value: None,
                    at_ns: now,
                });
            }
            let slice = (deadline_ns - now).min(plan.max_block_ns.max(1));
            block(x, Duration::from_nanos(slice))?;
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_rt::clock::MockClock;

    /// A fake transport on mock time: a sample becomes receivable at `arrives_ns`.
    struct Fake<'a> {
        clock: &'a MockClock,
        arrives_ns: u64,
        taken: bool,
        polls: u64,
        blocks: Vec<Duration>,
        fail_at_poll: Option<u64>,
    }

    impl<'a> Fake<'a> {
        fn new(clock: &'a MockClock, arrives_ns: u64) -> Self {
            Fake {
                clock,
                arrives_ns,
                taken: false,
                polls: 0,
                blocks: Vec::new(),
                fail_at_poll: None,
            }
        }

        fn receive(&mut self) -> Result<Option<u32>, TransportError> {
            self.polls += 1;
            if self.fail_at_poll == Some(self.polls) {
                return Err(TransportError::Receive {
                    what: "test",
                    reason: "broken".into(),
                });
            }
            if !self.taken && self.clock.now_ns() >= self.arrives_ns {
                self.taken = true;
                return Ok(Some(7));
            }
            Ok(None)
        }

        /// Wakes when the sample arrives (if within the timeout), 20 µs late like the VM.
        fn block(&mut self, timeout: Duration) -> Result<(), TransportError> {
            self.blocks.push(timeout);
            let now = self.clock.now_ns();
            let until = now + timeout.as_nanos() as u64;
            if self.arrives_ns <= until && self.arrives_ns > now {
                self.clock.set_ns(self.arrives_ns + 20_000);
            } else {
                self.clock.set_ns(until);
            }
            Ok(())
        }
    }

    fn plan(strategy: WaitStrategy) -> WaitPlan {
        WaitPlan {
            strategy,
            spin_window_ns: 50_000,
            max_block_ns: 1_000_000,
        }
    }

    fn run(fake: &mut Fake<'_>, p: &WaitPlan, expected: u64, deadline: u64) -> Received<u32> {
        let clock = fake.clock;
        receive(
            fake,
            clock,
            p,
            expected,
            deadline,
            |f: &mut Fake<'_>| f.receive(),
            |f: &mut Fake<'_>, d| f.block(d),
        )
        .unwrap()
    }

    #[test]
    fn spin_never_sleeps_and_takes_the_sample_on_arrival() {
        let clock = MockClock::new(0).with_spin_step(100);
        let mut f = Fake::new(&clock, 300_000);
        let r = run(&mut f, &plan(WaitStrategy::Spin), 250_000, 1_000_000);
        assert_eq!(r.value, Some(7));
        assert!(r.at_ns >= 300_000 && r.at_ns < 300_200, "{}", r.at_ns);
        assert_eq!(clock.sleeps(), 0);
        assert!(f.blocks.is_empty());
    }

    #[test]
    fn predict_sleeps_until_the_window_before_the_expected_instant() {
        let clock = MockClock::new(0)
            .with_spin_step(100)
            .with_sleep_latency(20_000);
        let mut f = Fake::new(&clock, 1_005_000);
        let r = run(&mut f, &plan(WaitStrategy::Predict), 1_000_000, 1_500_000);
        assert_eq!(r.value, Some(7));
        assert_eq!(clock.sleeps(), 1);
        assert_eq!(clock.last_sleep_target_ns(), 950_000);
        assert!(r.at_ns >= 1_005_000 && r.at_ns < 1_005_200, "{}", r.at_ns);
    }

    #[test]
    fn every_strategy_gives_up_at_the_deadline() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::Predict,
            WaitStrategy::Blocking,
        ] {
            let clock = MockClock::new(0).with_spin_step(1_000);
            let mut f = Fake::new(&clock, u64::MAX);
            let r = run(&mut f, &plan(s), 100_000, 2_500_000);
            assert_eq!(r.value, None, "{s}");
            assert!(
                r.at_ns >= 2_500_000 && r.at_ns < 2_501_000,
                "{s}: {}",
                r.at_ns
            );
            if s == WaitStrategy::Blocking {
                // 1 ms slices, the last one cut at the deadline.
                assert_eq!(
                    f.blocks,
                    vec![
                        Duration::from_millis(1),
                        Duration::from_millis(1),
                        Duration::from_micros(500)
                    ]
                );
            }
        }
    }

    #[test]
    fn blocking_wakes_on_the_sample_without_spinning() {
        let clock = MockClock::new(0);
        let mut f = Fake::new(&clock, 2_300_000);
        let r = run(&mut f, &plan(WaitStrategy::Blocking), 0, 10_000_000);
        assert_eq!(r.value, Some(7));
        assert_eq!(r.at_ns, 2_320_000, "the wake-up is paid");
        assert_eq!(f.blocks.len(), 3);
        assert_eq!(f.polls, 4);
    }

    #[test]
    fn a_queued_sample_is_taken_at_once_by_every_strategy() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::Predict,
            WaitStrategy::Blocking,
        ] {
            let clock = MockClock::new(5_000);
            let mut f = Fake::new(&clock, 0);
            let r = run(&mut f, &plan(s), 1_000_000, 2_000_000);
            assert_eq!((r.value, r.at_ns, f.polls), (Some(7), 5_000, 1), "{s}");
            assert_eq!(clock.sleeps(), 0);
        }
    }

    #[test]
    fn transport_errors_end_the_wait() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::Predict,
            WaitStrategy::Blocking,
        ] {
            let clock = MockClock::new(0).with_spin_step(1_000);
            let mut f = Fake::new(&clock, u64::MAX);
            f.fail_at_poll = Some(3);
            let err = receive(
                &mut f,
                &clock,
                &plan(s),
                10_000,
                u64::MAX,
                |f: &mut Fake<'_>| f.receive(),
                |f: &mut Fake<'_>, d| f.block(d),
            )
            .unwrap_err();
            assert!(matches!(err, TransportError::Receive { .. }), "{s}");
        }
    }
}
