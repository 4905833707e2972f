//! What both daemons count, keep and report about the faults they meet (issue 6), written once:
//!
//! - [`Rejections`]: samples (or commands) rejected and never applied, counted by reason; the
//!   first four reasons are the receiver's own checks of a sample ([`SampleError`]), the rest
//!   each side's sequence and run rules. Counting is an array increment (the hot loop).
//! - [`TripLog`]: the watchdog's trips, counted exactly, the first `N − 1` and the latest kept
//!   in detail (a trip the caller marks notable, a peer found dead or gone, is never the one
//!   dropped), in memory allocated before the loop.
//! - [`PeerInquiry`]: the question "is the peer dead or only slow?" asked of the transport when
//!   a watchdog trips, and its answer collected later, off the loop thread's hot path.
//! - [`fault_entry`]: one entry of contract.md's `faults` (`kind`, `count`, `first_tick`,
//!   `first_t_s`, `ticks_to_safe`, `detail`), as plant.json, controller.json and report.json
//!   carry them.
//! - [`inject`]: the `--inject` grammar and its per-tick schedule (issue 20), the faults a run
//!   injects on purpose, read the same way by every runner.
//!
//! Nothing here allocates per tick; the text and JSON are made after the loop (or at a trip, a
//! fault, which already prints a line).

use std::collections::BTreeMap;

use fuzzloop_protocol::SampleError;
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_transport::PeerState;
use serde::{Deserialize, Serialize};

mod abort;
pub mod inject;
pub use abort::{AbortReason, Aborted};

/// The reasons of a receiver's own checks of a sample ([`SampleError`]), the first four of every
/// [`Rejections`] table: a NaN or infinite value (`non_finite`), a count outside
/// 1..=MAX (`count_out_of_range`), an unknown flag bit (`unknown_flags`), any other check
/// (`invalid`).
pub const CHECK_REASONS: [&str; 4] = [
    "non_finite",
    "count_out_of_range",
    "unknown_flags",
    "invalid",
];

/// A daemon's table of reject reasons: [`CHECK_REASONS`], then the daemon's own `reasons`
/// (the names its json's `rejected` uses), as the array [`Rejections::new`] takes.
///
/// ```
/// const REASONS: [&str; 6] = fuzzloop_faults::reject_reasons!["wrong_count", "duplicate"];
/// assert_eq!(REASONS[0], "non_finite");
/// assert_eq!(REASONS[5], "duplicate");
/// ```
#[macro_export]
macro_rules! reject_reasons {
    ($($reason:literal),* $(,)?) => {
        [
            $crate::CHECK_REASONS[0],
            $crate::CHECK_REASONS[1],
            $crate::CHECK_REASONS[2],
            $crate::CHECK_REASONS[3],
            $($reason),*
        ]
    };
}

/// The index in [`CHECK_REASONS`] (and so in every [`Rejections`] table) of a failed check.
pub fn check_reason(e: &SampleError) -> usize {
    match e {
        SampleError::NonFinite { .. } => 0,
        SampleError::CountOutOfRange { .. } => 1,
        SampleError::UnknownFlags { .. } => 2,
        SampleError::Invalid { .. } => 3,
    }
}

/// Rejected samples by reason: `N` reasons, of which the first four are [`CHECK_REASONS`], and
/// where the first one was seen.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejections {
    reasons: &'static [&'static str],
    counts: [u64; MAX_REASONS],
    first: Option<(u64, f64)>,
}

/// The most reasons a [`Rejections`] can count.
pub const MAX_REASONS: usize = 16;

impl Rejections {
    /// A table of `reasons`, all counts 0. The first four must be [`CHECK_REASONS`] (checked:
    /// a table that breaks it is a programming error, caught by the daemons' first test).
    pub fn new(reasons: &'static [&'static str]) -> Self {
        assert!(
            reasons.len() >= CHECK_REASONS.len()
                && reasons.len() <= MAX_REASONS
                && reasons[..CHECK_REASONS.len()] == CHECK_REASONS,
            "the first reasons must be CHECK_REASONS, and there are at most MAX_REASONS"
        );
        Rejections {
            reasons,
            counts: [0; MAX_REASONS],
            first: None,
        }
    }

    /// Counts one rejection for reason `i` of tick (sequence number) `tick` at plant time
    /// `t_s`. An `i` out of range counts as `invalid`. Never allocates.
    #[inline]
    pub fn reject(&mut self, i: usize, tick: u64, t_s: f64) {
        let i = if i < self.reasons.len() { i } else { 3 };
        self.counts[i] += 1;
        if self.first.is_none() {
            self.first = Some((tick, if t_s.is_finite() { t_s } else { 0.0 }));
        }
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The count of reason `name` (0 for a name not in the table).
    pub fn count(&self, name: &str) -> u64 {
        self.reasons
            .iter()
            .position(|r| *r == name)
            .map_or(0, |i| self.counts[i])
    }

    /// The counts, in the order of the reasons.
    pub fn counts(&self) -> &[u64] {
        &self.counts[..self.reasons.len()]
    }

    /// The tick and plant time of the first rejection (a non-finite time as 0).
    pub fn first(&self) -> Option<(u64, f64)> {
        self.first
    }

    /// Every reason with its count, for the daemons' JSON `rejected`.
    pub fn map(&self) -> BTreeMap<String, u64> {
        self.reasons
            .iter()
            .zip(self.counts)
            .map(|(k, v)| (k.to_string(), v))
            .collect()
    }

    /// The reasons with a count, as text: `non_finite 3, foreign_run 1`.
    pub fn text(&self) -> String {
        self.reasons
            .iter()
            .zip(self.counts)
            .filter(|(_, n)| *n > 0)
            .map(|(r, n)| format!("{r} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The `bad_sample` entry of `faults`, if anything was rejected: `what` says what was
    /// rejected and what that means (`commands rejected and never applied`).
    pub fn fault(&self, what: &str) -> Option<Fault> {
        let (tick, t_s) = self.first?;
        let count = self.total();
        (count > 0).then(|| {
            fault_entry(
                FaultKind::BadSample,
                count,
                tick,
                t_s,
                None,
                &format!("{what}: {}", self.text()),
            )
        })
    }
}

/// A watchdog's trips: the count is exact; the first `N − 1` and the latest are kept (the last
/// slot always holds the latest). `N ≥ 1`.
///
/// With [`push_keeping`](Self::push_keeping), a trip the caller calls notable (the peer was
/// found dead or gone: the trip a reader looks for) is not dropped when a later trip takes the
/// last slot: it moves to slot `N − 2`, so that from then on the first `N − 2`, the last
/// notable one and the latest are kept. A loaded machine's many stalls (seen: 85 trips, the
/// controller alive each time) then cannot push a killed peer's trip out of the record.
#[derive(Debug, Clone, PartialEq)]
pub struct TripLog<T: Copy, const N: usize> {
    slots: [Option<T>; N],
    count: u64,
    /// Whether slot `N − 2` holds a notable trip moved there, not the `N − 1`th trip.
    notable_kept: bool,
}

impl<T: Copy, const N: usize> Default for TripLog<T, N> {
    fn default() -> Self {
        TripLog {
            slots: [None; N],
            count: 0,
            notable_kept: false,
        }
    }
}

impl<T: Copy, const N: usize> TripLog<T, N> {
    /// Records a trip; returns its slot (for [`get_mut`](Self::get_mut) later). Never allocates.
    pub fn push(&mut self, trip: T) -> usize {
        let slot = (self.count as usize).min(N - 1);
        self.slots[slot] = Some(trip);
        self.count += 1;
        slot
    }

    /// [`push`](Self::push), but when the trip would overwrite a latest trip that `notable`
    /// holds for (`N ≥ 3`), that one moves to slot `N − 2` first. Never allocates.
    pub fn push_keeping(&mut self, trip: T, notable: impl Fn(&T) -> bool) -> usize {
        if N >= 3
            && self.count as usize >= N
            && let Some(latest) = self.slots[N - 1]
            && notable(&latest)
        {
            self.slots[N - 2] = Some(latest);
            self.notable_kept = true;
        }
        self.push(trip)
    }

    /// Trips so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The trip in `slot`.
    pub fn get_mut(&mut self, slot: usize) -> Option<&mut T> {
        self.slots.get_mut(slot)?.as_mut()
    }

    /// The slot of the latest trip.
    pub fn latest_slot(&self) -> Option<usize> {
        Some((self.count.checked_sub(1)? as usize).min(N - 1))
    }

    /// The latest trip.
    pub fn latest_mut(&mut self) -> Option<&mut T> {
        let slot = self.latest_slot()?;
        self.get_mut(slot)
    }

    /// The first trip.
    pub fn first(&self) -> Option<&T> {
        self.slots[0].as_ref()
    }

    /// The trips kept, in order.
    pub fn kept(&self) -> impl Iterator<Item = &T> {
        self.slots.iter().flatten()
    }

    /// With more trips than kept: `28 trips in all, the first 7 and the last shown`, or, when a
    /// notable trip was kept, `28 trips in all, the first 6, the last with the peer dead or gone,
    /// and the last shown`.
    pub fn truncation_note(&self) -> Option<String> {
        (self.count as usize > N).then(|| {
            if self.notable_kept {
                format!(
                    "{} trips in all, the first {}, the last with the peer dead or gone, and the \
                     last shown",
                    self.count,
                    N - 2
                )
            } else {
                format!(
                    "{} trips in all, the first {} and the last shown",
                    self.count,
                    N - 1
                )
            }
        })
    }

    /// The `faults` entry of kind `kind` (`controller_lost`, `plant_lost`), if the watchdog
    /// tripped: `first` gives a trip's tick and plant time, `text` its detail; the detail joins
    /// every trip kept and the truncation note.
    pub fn fault(
        &self,
        kind: FaultKind,
        ticks_to_safe: Option<u64>,
        first: impl Fn(&T) -> (u64, f64),
        text: impl Fn(&T) -> String,
    ) -> Option<Fault> {
        let (tick, t_s) = first(self.first()?);
        let mut detail: Vec<String> = self.kept().map(text).collect();
        detail.extend(self.truncation_note());
        Some(fault_entry(
            kind,
            self.count,
            tick,
            t_s,
            ticks_to_safe,
            &detail.join("; "),
        ))
    }
}

/// One entry of contract.md's `faults`, as plant.json, controller.json and report.json carry it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// What happened.
    pub kind: FaultKind,
    /// How often.
    pub count: u64,
    /// The first tick it happened at.
    pub first_tick: u64,
    /// That tick's time.
    pub first_t_s: f64,
    /// Ticks from the first occurrence to the safe state, where there is one.
    pub ticks_to_safe: Option<u64>,
    /// Free text: counts by reason, every trip kept; for an injected item, the item.
    pub detail: String,
    /// The fault was injected on purpose (`--inject`), not met.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub injected: bool,
}

/// The kinds of [`Fault`] (contract.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Samples or commands rejected and never applied.
    BadSample,
    /// The controller's watchdog: no sample for K periods.
    PlantLost,
    /// The plant's watchdog: no valid command for K ticks.
    ControllerLost,
    /// A daemon died without writing its files (the supervisor or `merge` saw it).
    DaemonDied,
    /// Samples a receiver dropped unrecorded: outside the run's ticks (`seq` ≥ N), a repeated
    /// tick, another run, or invalid (issue 14: a flooding peer). `run --plant external`'s
    /// telemetry recorder reports it.
    DroppedSamples,
    /// An item of `--inject` (contract.md, Additions): `detail` is the item, `count` the ticks
    /// it touched, `injected` is true.
    Injected,
}

impl FaultKind {
    /// The name contract.md gives it (`bad_sample`).
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::BadSample => "bad_sample",
            FaultKind::PlantLost => "plant_lost",
            FaultKind::ControllerLost => "controller_lost",
            FaultKind::DaemonDied => "daemon_died",
            FaultKind::DroppedSamples => "dropped_samples",
            FaultKind::Injected => "injected",
        }
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One entry of contract.md's `faults`.
pub fn fault_entry(
    kind: FaultKind,
    count: u64,
    first_tick: u64,
    first_t_s: f64,
    ticks_to_safe: Option<u64>,
    detail: &str,
) -> Fault {
    Fault {
        kind,
        count,
        first_tick,
        first_t_s,
        ticks_to_safe,
        detail: detail.to_string(),
        injected: false,
    }
}

/// The peer question of a watchdog trip: asked of the transport (which answers from a helper
/// thread: iceoryx2's dead-node detection reads node files and takes milliseconds), collected
/// when it is there, never waited for in the loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PeerInquiry {
    /// The trip slot the answer belongs to, and when it was asked (clock ns).
    pending: Option<(usize, u64)>,
}

/// The answer to a [`PeerInquiry`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeerAnswer {
    /// The trip slot it belongs to.
    pub slot: usize,
    /// What the transport said.
    pub peer: PeerState,
    /// How long the answer took, in ms.
    pub took_ms: f64,
}

impl PeerInquiry {
    /// Asks, for trip `slot`: `ask` is the transport's `ask_peer_state`. Its error is returned
    /// for the caller to report; this question is then not pending (an earlier one still is).
    pub fn ask<E>(&mut self, slot: usize, ask: impl FnOnce() -> Result<(), E>) -> Result<(), E> {
        ask()?;
        self.pending = Some((slot, monotonic_ns()));
        Ok(())
    }

    /// Whether an answer is awaited.
    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// The answer, if it came: `poll` is the transport's `poll_peer_state` (never blocks).
    pub fn poll<E>(
        &mut self,
        poll: impl FnOnce() -> Result<Option<PeerState>, E>,
    ) -> Result<Option<PeerAnswer>, E> {
        let Some((slot, asked_ns)) = self.pending else {
            return Ok(None);
        };
        let Some(peer) = poll()? else {
            return Ok(None);
        };
        self.pending = None;
        Ok(Some(PeerAnswer {
            slot,
            peer,
            took_ms: monotonic_ns().saturating_sub(asked_ns) as f64 * 1e-6,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REASONS: [&str; 6] = reject_reasons!["foreign_run", "duplicate"];

    #[test]
    fn rejections_count_by_reason_and_remember_the_first() {
        let mut r = Rejections::new(&REASONS);
        assert_eq!((r.total(), r.fault("x")), (0, None));
        let nan = SampleError::NonFinite {
            field: "v",
            index: 0,
        };
        r.reject(check_reason(&nan), 7, f64::NAN);
        r.reject(5, 9, 0.009);
        r.reject(5, 10, 0.010);
        r.reject(99, 11, 0.011); // out of range: counted as invalid
        assert_eq!(r.total(), 4);
        assert_eq!(
            (r.count("duplicate"), r.count("invalid"), r.count("nope")),
            (2, 1, 0)
        );
        assert_eq!(r.first(), Some((7, 0.0)), "a NaN time is reported as 0");
        assert_eq!(r.text(), "non_finite 1, invalid 1, duplicate 2");
        assert_eq!(r.map().len(), 6);
        let f = r.fault("commands rejected and never applied").unwrap();
        assert_eq!(f.kind, FaultKind::BadSample);
        assert_eq!((f.count, f.first_tick, f.ticks_to_safe), (4, 7, None));
        assert_eq!(
            f.detail,
            "commands rejected and never applied: non_finite 1, invalid 1, duplicate 2"
        );
    }

    #[test]
    #[should_panic(expected = "CHECK_REASONS")]
    fn a_table_must_start_with_the_check_reasons() {
        Rejections::new(&["foreign_run", "a", "b", "c"]);
    }

    #[test]
    fn the_trip_log_keeps_the_first_and_the_latest() {
        let mut log: TripLog<u64, 3> = TripLog::default();
        assert!(
            log.fault(FaultKind::PlantLost, None, |t| (*t, 0.0), |t| t.to_string())
                .is_none()
        );
        assert!(log.latest_mut().is_none() && log.latest_slot().is_none());
        for k in [10, 20, 30, 40, 50] {
            log.push(k);
        }
        assert_eq!((log.count(), log.latest_slot()), (5, Some(2)));
        assert_eq!(log.kept().copied().collect::<Vec<_>>(), [10, 20, 50]);
        *log.latest_mut().unwrap() += 1;
        assert_eq!(log.first(), Some(&10));
        let f = log
            .fault(
                FaultKind::PlantLost,
                Some(10),
                |t| (*t, *t as f64 * 1e-3),
                |t| format!("tick {t}"),
            )
            .unwrap();
        assert_eq!((f.count, f.first_tick, f.ticks_to_safe), (5, 10, Some(10)));
        let json = serde_json::to_value(&f).unwrap();
        assert_eq!(json["kind"], "plant_lost");
        assert_eq!(
            f.detail,
            "tick 10; tick 20; tick 51; 5 trips in all, the first 2 and the last shown"
        );
    }

    #[test]
    fn a_notable_trip_is_not_dropped_for_a_later_one() {
        let mut log: TripLog<u64, 4> = TripLog::default();
        let odd = |t: &u64| t % 2 == 1;
        for k in [10, 20, 30, 40, 50, 61, 70, 80] {
            log.push_keeping(k, odd);
        }
        // 61 took the last slot, then 70 came: 61 moved to the slot of 30.
        assert_eq!(log.count(), 8);
        assert_eq!(log.kept().copied().collect::<Vec<_>>(), [10, 20, 61, 80]);
        assert_eq!(
            log.truncation_note().unwrap(),
            "8 trips in all, the first 2, the last with the peer dead or gone, and the last shown"
        );
        // A later notable one replaces it; the latest is always the latest.
        log.push_keeping(91, odd);
        log.push_keeping(100, odd);
        assert_eq!(log.kept().copied().collect::<Vec<_>>(), [10, 20, 91, 100]);
        // Without a notable trip the policy is push's.
        let mut plain: TripLog<u64, 4> = TripLog::default();
        for k in [10, 20, 30, 40, 50, 60] {
            plain.push_keeping(k, odd);
        }
        assert_eq!(plain.kept().copied().collect::<Vec<_>>(), [10, 20, 30, 60]);
        assert_eq!(
            plain.truncation_note().unwrap(),
            "6 trips in all, the first 3 and the last shown"
        );
    }

    #[test]
    fn the_peer_inquiry_answers_once_for_its_slot() {
        let mut q = PeerInquiry::default();
        assert_eq!(
            q.poll(|| Ok::<_, ()>(Some(PeerState::Gone))),
            Ok(None),
            "nothing asked"
        );
        assert_eq!(q.ask(3, || Err("no")), Err("no"));
        assert!(!q.is_pending());
        q.ask(3, || Ok::<_, ()>(())).unwrap();
        assert!(q.is_pending());
        assert_eq!(q.poll(|| Ok::<_, ()>(None)), Ok(None), "not there yet");
        let a = q
            .poll(|| Ok::<_, ()>(Some(PeerState::Alive { pid: Some(5) })))
            .unwrap()
            .unwrap();
        assert_eq!((a.slot, a.peer), (3, PeerState::Alive { pid: Some(5) }));
        assert!(a.took_ms >= 0.0);
        assert!(!q.is_pending());
    }
}
