//! The peer's clock in ours, NTP-style, for transports whose two ends may run on two hosts
//! (zenoh): there is no shared CLOCK_MONOTONIC across hosts, so the checks that compare a peer's
//! stamp with our clock (the controller's `future` rejection, the `predict` wait's expected
//! arrival, the late-command check) map the peer's stamps into our clock first.
//!
//! One exchange gives four stamps: t1 our send, t2 the peer's receive, t3 the peer's send, t4 our
//! receive (t1, t4 on our clock; t2, t3 on the peer's). `offset` is what a peer stamp needs
//! added to read on our clock (`ours = peer + offset`):
//!
//! ```text
//! offset = ((t1 − t2) + (t4 − t3)) / 2      round trip δ = (t4 − t1) − (t3 − t2)
//! ```
//!
//! (the textbook form ((t2 − t1) + (t3 − t4)) / 2 is the same figure with the opposite sign: the
//! peer's clock minus ours; with the controller estimating and the plant answering it is the
//! issue's "plant clock in the controller's"). Its error is at most δ/2, and exact when the two one-way delays are
//! equal. [`OffsetEstimator`] keeps the last [`WINDOW`] exchanges and answers with the one of
//! the smallest round trip (the one queued least, so the least asymmetric, as NTP's clock filter
//! does). [`PeerClock`] is what the loops read: shared (one host), estimated, or not known yet.
//!
//! Pure arithmetic on integers: no allocation, no clock read.

/// How many exchanges the estimate is chosen from.
pub const WINDOW: usize = 16;

/// The peer's clock as a loop sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerClock {
    /// Both ends read the same CLOCK_MONOTONIC (one host: iceoryx2, udp, uds).
    Shared,
    /// Estimated from round trips: a peer stamp `p` is `p + offset_ns` on our clock, within
    /// `error_ns` (half the round trip of the exchange the estimate came from).
    Estimated {
        /// Add to a peer stamp to get our clock's reading.
        offset_ns: i64,
        /// The bound of the estimate's error.
        error_ns: u64,
    },
    /// No exchange answered yet.
    Unknown,
}

impl PeerClock {
    /// Whether one-way latencies (a peer stamp subtracted from ours) mean anything: only on a
    /// shared clock.
    pub fn shared(&self) -> bool {
        matches!(self, PeerClock::Shared)
    }

    /// A peer stamp on our clock (`None` while unknown). Saturates at 0 and `u64::MAX`.
    pub fn to_local(&self, peer_ns: u64) -> Option<u64> {
        match *self {
            PeerClock::Shared => Some(peer_ns),
            PeerClock::Estimated { offset_ns, .. } => Some(shift(peer_ns, offset_ns)),
            PeerClock::Unknown => None,
        }
    }

    /// Our reading `local_ns` on the peer's clock, pushed later by the estimate's error: the
    /// latest instant the peer's clock can show now. A peer stamp after it cannot be real (the
    /// controller's `future` rejection). `u64::MAX` while unknown: nothing can be judged.
    pub fn latest_peer_now(&self, local_ns: u64) -> u64 {
        match *self {
            PeerClock::Shared => local_ns,
            PeerClock::Estimated {
                offset_ns,
                error_ns,
            } => shift(local_ns, offset_ns.saturating_neg()).saturating_add(error_ns),
            PeerClock::Unknown => u64::MAX,
        }
    }
}

/// `v + d`, saturating at 0 and `u64::MAX`.
fn shift(v: u64, d: i64) -> u64 {
    if d >= 0 {
        v.saturating_add(d as u64)
    } else {
        v.saturating_sub(d.unsigned_abs())
    }
}

/// One exchange's result.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    /// The peer's clock in ours (`ours = peer + offset_ns`).
    pub offset_ns: i64,
    /// The round trip without the peer's turnaround, δ.
    pub rtt_ns: u64,
}

impl Exchange {
    /// The exchange of stamps t1 (our send), t2 (peer receive), t3 (peer send), t4 (our
    /// receive); `None` when they cannot be real (t4 < t1, t3 < t2, or a turnaround longer than
    /// the round trip).
    pub fn from_stamps(t1: u64, t2: u64, t3: u64, t4: u64) -> Option<Self> {
        if t4 < t1 || t3 < t2 {
            return None;
        }
        let rtt = (t4 - t1).checked_sub(t3 - t2)?;
        let sum = (i128::from(t1) - i128::from(t2)) + (i128::from(t4) - i128::from(t3));
        let offset = i64::try_from(sum / 2).ok()?;
        Some(Exchange {
            offset_ns: offset,
            rtt_ns: rtt,
        })
    }
}

/// The last [`WINDOW`] exchanges; the estimate is the one of the smallest round trip.
#[derive(Debug, Clone, Default)]
pub struct OffsetEstimator {
    window: [Option<Exchange>; WINDOW],
    next: usize,
    count: u64,
}

impl OffsetEstimator {
    /// An estimator with no exchange.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the exchange of stamps t1..t4 (see [`Exchange::from_stamps`]); returns whether it
    /// was usable.
    pub fn add(&mut self, t1: u64, t2: u64, t3: u64, t4: u64) -> bool {
        match Exchange::from_stamps(t1, t2, t3, t4) {
            Some(x) => {
                self.window[self.next] = Some(x);
                self.next = (self.next + 1) % WINDOW;
                self.count += 1;
                true
            }
            None => false,
        }
    }

    /// How many usable exchanges were added.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The exchange of the smallest round trip in the window.
    pub fn best(&self) -> Option<Exchange> {
        self.window
            .iter()
            .flatten()
            .min_by_key(|x| x.rtt_ns)
            .copied()
    }

    /// The estimate as the loops read it ([`PeerClock::Unknown`] before the first exchange).
    pub fn peer_clock(&self) -> PeerClock {
        match self.best() {
            Some(x) => PeerClock::Estimated {
                offset_ns: x.offset_ns,
                error_ns: x.rtt_ns.div_ceil(2),
            },
            None => PeerClock::Unknown,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One exchange with the peer's clock at `ours + peer_ahead`, delays `out` and `back`, and a
    /// turnaround `turn`, starting at our `t1`.
    fn stamps(t1: u64, peer_ahead: i64, out: u64, turn: u64, back: u64) -> (u64, u64, u64, u64) {
        let t2 = shift(t1 + out, peer_ahead);
        let t3 = t2 + turn;
        let t4 = t1 + out + turn + back;
        (t1, t2, t3, t4)
    }

    #[test]
    fn symmetric_delays_give_the_exact_offset() {
        for ahead in [0_i64, 5_000_000_000, -3_000_000_000, 17] {
            let (t1, t2, t3, t4) = stamps(10_000_000_000, ahead, 40_000, 7_000, 40_000);
            let x = Exchange::from_stamps(t1, t2, t3, t4).unwrap();
            assert_eq!(x.offset_ns, -ahead, "ours = peer + offset");
            assert_eq!(x.rtt_ns, 80_000);
        }
    }

    #[test]
    fn asymmetric_delays_err_by_half_the_difference_and_the_minimum_rtt_wins() {
        let ahead = 2_500_000_000_i64;
        let mut e = OffsetEstimator::new();
        assert_eq!(e.peer_clock(), PeerClock::Unknown);
        // Queued exchanges: out 30 µs + a queue of up to 900 µs, back 30 µs.
        for i in 0..WINDOW as u64 {
            let queue = 100_000 + (i * 53_000) % 800_000;
            let (t1, t2, t3, t4) = stamps(
                1_000_000_000 + i * 1_000_000,
                ahead,
                30_000 + queue,
                5_000,
                30_000,
            );
            assert!(e.add(t1, t2, t3, t4));
        }
        // One quiet exchange: 30 µs out, 34 µs back.
        let (t1, t2, t3, t4) = stamps(2_000_000_000, ahead, 30_000, 5_000, 34_000);
        assert!(e.add(t1, t2, t3, t4));
        let best = e.best().unwrap();
        assert_eq!(best.rtt_ns, 64_000);
        // Error = (out − back)/2 = −2 µs, within rtt/2.
        assert_eq!(best.offset_ns, -ahead + 2_000);
        let PeerClock::Estimated {
            offset_ns,
            error_ns,
        } = e.peer_clock()
        else {
            panic!("no estimate")
        };
        assert_eq!((offset_ns, error_ns), (-ahead + 2_000, 32_000));
        assert!((offset_ns + ahead).unsigned_abs() <= error_ns);
        // It leaves the window after WINDOW newer exchanges.
        for i in 0..WINDOW as u64 {
            let (t1, t2, t3, t4) =
                stamps(3_000_000_000 + i * 1_000_000, ahead, 200_000, 5_000, 30_000);
            e.add(t1, t2, t3, t4);
        }
        assert_eq!(e.best().unwrap().rtt_ns, 230_000);
        assert_eq!(e.count(), 2 * WINDOW as u64 + 1);
    }

    #[test]
    fn impossible_stamps_are_refused() {
        assert_eq!(Exchange::from_stamps(10, 5, 4, 20), None, "t3 < t2");
        assert_eq!(Exchange::from_stamps(10, 5, 6, 9), None, "t4 < t1");
        assert_eq!(
            Exchange::from_stamps(10, 0, 100, 20),
            None,
            "turnaround > round trip"
        );
        let mut e = OffsetEstimator::new();
        assert!(!e.add(10, 5, 4, 20));
        assert_eq!(e.count(), 0);
    }

    #[test]
    fn mapping_a_peer_stamp_and_the_latest_peer_now() {
        let c = PeerClock::Estimated {
            offset_ns: -1_000,
            error_ns: 50,
        };
        assert_eq!(c.to_local(5_000), Some(4_000));
        assert_eq!(c.latest_peer_now(4_000), 5_050);
        assert_eq!(c.to_local(10), Some(0), "saturates");
        assert!(!c.shared());
        assert_eq!(PeerClock::Shared.to_local(7), Some(7));
        assert_eq!(PeerClock::Shared.latest_peer_now(7), 7);
        assert!(PeerClock::Shared.shared());
        assert_eq!(PeerClock::Unknown.to_local(7), None);
        assert_eq!(PeerClock::Unknown.latest_peer_now(7), u64::MAX);
    }
}
