//! What every loop keeps while it runs, whatever its role: the latency phases, the rows of its
//! CSV, the rejected-sample counts, the watchdog's trips with the dead-or-slow question about the
//! peer, the late/overrun counters, and the once-a-second status line.
//!
//! A role's loop holds a [`LoopCore`] beside its own state and calls into it; the node sequence
//! ([`crate::node`]) builds it before the loop and turns it into the summary file after.
//! Everything is allocated in [`LoopCore::new`]; the per-tick calls ([`LoopCore::record`],
//! [`LoopCore::reject`], [`LoopCore::status`], [`Rows::push`]) allocate nothing. A watchdog trip
//! (a fault) prints one line to stderr, and one when the transport has answered about the peer.

use fuzzloop_faults::{AbortReason, Aborted, PeerAnswer, PeerInquiry, Rejections, TripLog};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::latency::{LatencySet, PhaseId};
use fuzzloop_rt::status::{StatusBoard, StatusUpdate};
use fuzzloop_transport::PeerState;

use crate::daemon::NodeError;
use crate::files::Mode;
use crate::flight::{Counters, FLIGHT_SCHEMA_VERSION, FlightMeta, FlightRecord};
use crate::rows::Rows;

/// How many watchdog trips a loop keeps the details of (the count is exact beyond it; the last
/// slot always holds the latest).
pub const TRIPS_KEPT: usize = 8;

/// The most latency phases a role records.
pub const MAX_PHASES: usize = 4;

/// A watchdog trip as a role records it: whatever it keeps, plus what the transport said about
/// the peer once it answered.
pub trait Trip: Copy {
    /// Notes the transport's answer about the peer.
    fn set_peer(&mut self, peer: PeerState);
    /// The peer as the transport answered for this trip.
    fn peer(&self) -> PeerState;
    /// Notes how many of the peer's samples or commands arrived and were rejected between the
    /// last valid one and the trip.
    fn set_rejected(&mut self, n: u64);
    /// See [`set_rejected`](Self::set_rejected).
    fn rejected(&self) -> u64;
    /// A trip the record keeps whatever comes after it: the peer was found dead or gone.
    fn notable(&self) -> bool {
        matches!(self.peer(), PeerState::Dead { .. } | PeerState::Gone)
    }
}

/// What a trip says of the peer (`peer` is `plant` or `controller`): that what it sends arrived
/// and was rejected, when it was, else what the transport answered about it.
pub fn peer_text<T: Trip>(peer: &str, trip: &T) -> String {
    if trip.rejected() > 0 {
        let what = if peer == "plant" {
            "samples"
        } else {
            "commands"
        };
        format!(
            "the {peer} is sending, but {} {what} arrived and were rejected (see `rejected`)",
            trip.rejected()
        )
    } else {
        format!("the {peer} is {}", trip.peer())
    }
}

/// What [`LoopCore::new`] allocates for.
#[derive(Debug, Clone)]
pub struct CoreSpec {
    /// The daemon's name in messages (`plant-daemon`).
    pub daemon: &'static str,
    /// The peer in messages (`controller`).
    pub peer: &'static str,
    /// The latency phases, at most [`MAX_PHASES`].
    pub phases: &'static [&'static str],
    /// The rejection reasons (starting with `fuzzloop_faults::CHECK_REASONS`).
    pub reasons: &'static [&'static str],
    /// The CSV's columns after `seq`.
    pub header: Vec<String>,
    /// The CSV's 0/1 flag columns, last (none, or the plant's `late`, `skipped`).
    pub flags: &'static [&'static str],
    /// Rows (and latency samples) to reserve.
    pub capacity: usize,
    /// T in seconds (the status line's cadence).
    pub period_s: f64,
    /// `plant` or `controller`.
    pub role: &'static str,
    /// What the flight record says it is of: config label, loop name, mode, transport.
    pub about: RecordAbout,
    /// Where the flight record lives: `None` in memory only (tests, a loop driven
    /// in-process), else the live directory (a tmpfs) and the symlink in the run directory.
    pub live: Option<(std::path::PathBuf, std::path::PathBuf)>,
}

/// What a flight record says it is of (its [`FlightMeta`] beyond the layout).
#[derive(Debug, Clone, Default)]
pub struct RecordAbout {
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// How the loop runs.
    pub mode: Mode,
    /// The transport.
    pub transport: String,
}

/// What every loop keeps (see the module docs).
pub struct LoopCore<T: Trip> {
    /// The daemon's name in messages.
    pub daemon: &'static str,
    peer_noun: &'static str,
    /// The latency phases.
    pub latency: LatencySet,
    ids: [PhaseId; MAX_PHASES],
    n_phases: usize,
    board: StatusBoard,
    status_every: u64,
    /// The rows of the CSV.
    pub rows: Rows,
    /// Rejected samples or commands by reason, and the first.
    pub rejected: Rejections,
    /// Watchdog trips: the count, the first [`TRIPS_KEPT`] − 1 and the latest.
    pub trips: TripLog<T, TRIPS_KEPT>,
    /// Rejections counted up to the last valid sample or command ([`mark_valid`](Self::mark_valid)).
    rejected_mark: u64,
    peer: PeerInquiry,
    /// Late commands (see the summary's `late_commands`).
    pub late_commands: u64,
    /// Overruns (see the summary's `overruns`).
    pub overruns: u64,
    /// The interval log's start: tick 0's (or the first sample's) deadline; 0 before it.
    pub start_ns: u64,
    /// When the loop proper began (the first tick or sample); 0 before.
    pub first_ns: u64,
    /// The loop thread's page faults when tick 0's row was stored (the one system call the
    /// loop makes for it, once).
    pub faults_at_tick0: Option<fuzzloop_rt::process::PageFaults>,
}

impl<T: Trip> LoopCore<T> {
    /// Allocates everything for `spec.capacity` ticks; `board` shows the status line. A live
    /// flight record that does not fit its tmpfs is refused here, before the loop.
    pub fn new(spec: CoreSpec, board: StatusBoard) -> Result<Self, NodeError> {
        assert!(spec.phases.len() <= MAX_PHASES, "at most MAX_PHASES phases");
        let latency = LatencySet::new(
            spec.phases,
            fuzzloop_rt::latency::DEFAULT_MAX_NS,
            spec.capacity + 16,
        )?;
        let mut ids = [latency.id(spec.phases[0]).expect("a phase"); MAX_PHASES];
        for (id, name) in ids.iter_mut().zip(spec.phases) {
            *id = latency.id(name).expect("phase named in the spec");
        }
        let meta = FlightMeta {
            schema_version: FLIGHT_SCHEMA_VERSION,
            role: spec.role.to_string(),
            daemon: spec.daemon.to_string(),
            pid: std::process::id(),
            header: spec.header,
            flags: spec.flags.iter().map(|f| f.to_string()).collect(),
            phases: spec.phases.iter().map(|p| p.to_string()).collect(),
            reasons: spec.reasons.iter().map(|p| p.to_string()).collect(),
            capacity: spec.capacity as u64,
            period_s: spec.period_s,
            config: spec.about.config,
            loop_name: spec.about.loop_name,
            mode: spec.about.mode,
            transport: spec.about.transport,
        };
        let record = match &spec.live {
            None => FlightRecord::in_memory(meta),
            Some((dir, link)) => FlightRecord::create(meta, dir, link)?,
        };
        Ok(LoopCore {
            daemon: spec.daemon,
            peer_noun: spec.peer,
            latency,
            ids,
            n_phases: spec.phases.len(),
            board,
            status_every: ((1.0 / spec.period_s).round() as u64).max(1),
            rows: Rows::in_record(record),
            rejected: Rejections::new(spec.reasons),
            trips: TripLog::default(),
            rejected_mark: 0,
            peer: PeerInquiry::default(),
            late_commands: 0,
            overruns: 0,
            start_ns: 0,
            first_ns: 0,
            faults_at_tick0: None,
        })
    }

    /// Records `value_ns` for phase `i` (the spec's order) of the tick whose deadline is `at_ns`.
    #[inline]
    pub fn record(&mut self, i: usize, at_ns: u64, value_ns: u64) {
        self.latency.record(self.ids[i], at_ns, value_ns);
        self.rows.record_mut().push_sample(i, at_ns, value_ns);
    }

    /// Appends the tick's row (see [`Rows::push`]) and stores the counters beside it in the
    /// flight record, so that a kill after this call leaves both. `run_id` is the plant's run.
    #[inline]
    pub fn push_row(&mut self, seq: u64, parts: &[&[f64]], flags: u64, run_id: u64) -> bool {
        let pushed = self.rows.push(seq, parts, flags);
        let t_s = parts
            .first()
            .and_then(|p| p.first())
            .copied()
            .unwrap_or(0.0);
        let c = Counters {
            seq,
            t_s,
            late_commands: self.late_commands,
            overruns: self.overruns,
            trips: self.trips.count(),
            start_ns: self.start_ns,
            run_id,
            first_reject: self.rejected.first(),
            rejected: self.rejected.counts(),
        };
        self.rows.record_mut().put_counters(&c);
        if self.faults_at_tick0.is_none() {
            self.faults_at_tick0 = Some(fuzzloop_rt::process::thread_page_faults());
        }
        pushed
    }

    /// A valid sample or command arrived: rejections from now on are the peer's since it.
    #[inline]
    pub fn mark_valid(&mut self) {
        self.rejected_mark = self.rejected.total();
    }

    /// Counts a rejected sample or command by reason index.
    #[inline]
    pub fn reject(&mut self, reason: usize, tick: u64, t_s: f64) {
        self.rejected.reject(reason, tick, t_s);
    }

    /// Once a second (after tick `tick`, at `t_s`): the p99s so far and the counters onto the
    /// status board (formatting is the printer thread's). Returns whether it was that tick.
    #[inline]
    pub fn status(&self, tick: u64, t_s: f64) -> bool {
        if !(tick + 1).is_multiple_of(self.status_every) {
            return false;
        }
        let mut p99 = [0u64; MAX_PHASES];
        self.latency
            .quantiles_into(&self.ids[..self.n_phases], 0.99, &mut p99);
        self.board.publish(&StatusUpdate {
            tick,
            t_s,
            p99_ns: &p99[..self.n_phases],
            late_commands: self.late_commands,
            overruns: self.overruns,
        });
        true
    }

    /// The watchdog tripped: keep `trip` and ask whether the peer is dead or only slow (`ask`
    /// starts the question; the transport answers off the loop thread, see
    /// [`poll_peer`](Self::poll_peer)). `line` is said on stderr first.
    pub fn trip<E: std::fmt::Display>(
        &mut self,
        trip: T,
        line: std::fmt::Arguments<'_>,
        ask: impl FnOnce() -> Result<(), E>,
    ) {
        let mut trip = trip;
        let rejected = self.rejected.total() - self.rejected_mark;
        trip.set_rejected(rejected);
        let slot = self.trips.push_keeping(trip, T::notable);
        if rejected > 0 {
            // Not slow: it is sending, and what it sends is refused.
            eprintln!(
                "{}: {line}; {rejected} {} arrived since the last valid one and were rejected \
                 (see `rejected`)",
                self.daemon,
                if self.peer_noun == "plant" {
                    "samples"
                } else {
                    "commands"
                }
            );
        } else {
            eprintln!("{}: {line}", self.daemon);
        }
        if let Err(e) = self.peer.ask(slot, ask) {
            eprintln!(
                "{}: cannot ask whether the {} is dead: {e}",
                self.daemon, self.peer_noun
            );
        }
    }

    /// The transport's answer to the last peer question, if it came (noted in its trip and said
    /// on stderr). Never blocks.
    pub fn poll_peer<E>(
        &mut self,
        poll: impl FnOnce() -> Result<Option<PeerState>, E>,
    ) -> Result<Option<PeerAnswer>, E> {
        let a = self.peer.poll(poll)?;
        if let Some(a) = a {
            let mut rejected = 0;
            if let Some(t) = self.trips.get_mut(a.slot) {
                t.set_peer(a.peer);
                rejected = t.rejected();
            }
            if rejected > 0 && matches!(a.peer, PeerState::Alive { .. }) {
                eprintln!(
                    "{}: the {} is alive and sending, and what it sends is rejected ({rejected} \
                     since the last valid one; iceoryx2's dead-node detection answered in {:.1} ms)",
                    self.daemon, self.peer_noun, a.took_ms
                );
            } else {
                eprintln!(
                    "{}: the {} is {} (iceoryx2's dead-node detection answered in {:.1} ms)",
                    self.daemon, self.peer_noun, a.peer, a.took_ms
                );
            }
        }
        Ok(a)
    }

    /// Whether a peer question is still unanswered.
    pub fn peer_pending(&self) -> bool {
        self.peer.is_pending()
    }

    /// After the loop: waits (at most 1 s) for a peer answer still pending, for the report.
    pub fn settle<E>(
        &mut self,
        mut poll: impl FnMut() -> Result<Option<PeerState>, E>,
    ) -> Result<(), E> {
        let until = monotonic_ns() + 1_000_000_000;
        while self.peer.is_pending() && monotonic_ns() < until {
            self.poll_peer(&mut poll)?;
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        Ok(())
    }

    /// The bytes the recording takes per tick: the flight record's row and raw sample per
    /// phase, and the latency phases' own raw sample per phase.
    pub fn recording_bytes_per_tick(&self) -> u64 {
        self.rows.record().meta().bytes_per_tick() + self.latency.bytes_per_tick() as u64
    }
}

/// The `run.bound` rule both daemons apply to their state after each tick: the first entry that
/// is not finite or beyond ±`bound` stops the run, named by `name(i)` (`plant state x12 = 1e7 is
/// outside ±1e6 (run.bound)`). Allocates only when it stops the run.
pub fn bound_abort(
    who: &str,
    state: &[f64],
    bound: f64,
    t_s: f64,
    name: impl FnOnce(usize) -> String,
) -> Option<Aborted> {
    let i = state
        .iter()
        .position(|v| !v.is_finite() || v.abs() > bound)?;
    let name = name(i);
    let reason = if state[i].is_finite() {
        format!(
            "{who} state {name} = {:e} is outside ±{bound:e} (run.bound)",
            state[i]
        )
    } else {
        format!("{who} state {name} is not finite ({})", state[i])
    };
    Some(Aborted::new(AbortReason::Unbounded(reason), t_s))
}

/// Sleeps until `until_ns` on `clock`: an injected stall of a daemon (`--inject stall-plant`,
/// `stall-controller`), in slices that notice SIGINT/SIGTERM.
pub(crate) fn stall_until(
    clock: &fuzzloop_rt::clock::MonotonicClock,
    until_ns: u64,
    stop: &fuzzloop_rt::shutdown::Shutdown,
) {
    use fuzzloop_rt::clock::Clock;
    const SLICE_NS: u64 = 50_000_000;
    loop {
        let now = clock.now_ns();
        if now >= until_ns || stop.requested() {
            return;
        }
        clock.sleep_until_ns(until_ns.min(now + SLICE_NS));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_names_the_first_state_out_of_it() {
        let names = |i: usize| format!("x{}", i + 1);
        assert!(bound_abort("plant", &[1.0, -2.0], 10.0, 0.1, names).is_none());
        let a = bound_abort("plant", &[1.0, -20.0, f64::NAN], 10.0, 0.1, names).unwrap();
        assert_eq!(
            a.reason.to_string(),
            "plant state x2 = -2e1 is outside ±1e1 (run.bound)"
        );
        let a = bound_abort("controller", &[f64::NAN], 10.0, 0.2, names).unwrap();
        assert_eq!(
            a.reason.to_string(),
            "controller state x1 is not finite (NaN)"
        );
        assert_eq!(a.t_s, 0.2);
    }
}
