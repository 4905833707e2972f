//! The plant's loop: the real-time one (the plant owns the clock) and the lockstep one (no clock).
//!
//! Real time, tick k (deadline t_k = start + k·T on the drift-free [`Ticker`], policy `Skip`):
//!
//! 1. wake at t_k (sleep, then spin for `loop.spin_window`); record `wake` = woke − t_k. If the
//!    ticker skipped grid points (the previous tick overran them), integrate each of them first
//!    with the held command (a row with `late = 1`), and count them in `overruns`;
//! 2. read y_k, publish `PlantOutput{seq: k, deadline_ns: t_k, t_pub_ns: now, ..}`;
//! 3. wait for the command answering k until t_k + `command_deadline`·T (`spin`, `predict` — both
//!    spin at once here, the command is due within microseconds — or `blocking`). A command that
//!    fails its checks or the echo rules is rejected and counted, never applied; one for an earlier
//!    tick is stale and discarded. On arrival record `v_oneway` = receive − cmd.t_pub_ns and
//!    `control_delay` = receive − t_k. A stale answer to an earlier tick j is timed too
//!    (`control_delay` = receive − t_j, once per tick; received when the plant next looks, at a
//!    later tick's wait), so that the delay's tail holds the late ticks, not only the timely;
//! 4. no valid command in time: hold the previous one, count the tick in `late_commands`. The
//!    **watchdog** (issue 6) counts such ticks: at the K-th in a row (`loop.watchdog_ticks`) the
//!    plant applies its safe command (`loop.safe_command`: v = 0, or a linear ramp from the last
//!    command to 0) and stays in the safe state — outputs flagged `OUTPUT_FLAG_SAFE_STATE`,
//!    telemetry `TELEMETRY_FLAG_SAFE` — until a valid command answers again. At the tick it
//!    trips, after the tick's work, it asks the transport whether the controller is dead or only
//!    slow (iceoryx2's dead-node detection, which also removes a dead controller's resources) and
//!    says so on stderr (the transport answers from a helper thread, a few ticks later: the query
//!    takes milliseconds); while safe it re-sends its descriptor every
//!    `DESCRIPTOR_RESEND_PERIOD_MS`, so that a controller started by hand finds it, and notes the
//!    hellos of new controllers. Ticks the ticker skipped count too: the safe state is never
//!    more than K ticks after the last valid command;
//! 5. advance the plant over [t_k, t_{k+1}] with v held through the dead zone, store the row,
//!    publish telemetry, check the state against `run.bound`.
//!
//! Lockstep: the same steps without a clock or deadline: y_{k+1} is published as soon as command
//! k is applied; the wait blocks in 100 ms slices, checking SIGINT/SIGTERM and whether the
//! controller is still there. The ticks' `deadline_ns` are on a virtual grid start + k·T (the
//! echo rules check it), `wake` is not recorded, and `control_delay` runs from the publish of y_k.
//!
//! Nothing here allocates, locks (beyond iceoryx2's uncontended internals) or prints: the rows,
//! the histograms and the status board were all allocated before the loop. The one exception
//! is a watchdog trip (a fault): one line goes to stderr when it trips and one when the peer's
//! state is known.

use fuzzloop_faults::{PeerInquiry, Rejections, TripLog};
use fuzzloop_protocol::controller_to_plant::COMMAND_FLAG_LAST;
use fuzzloop_protocol::plant_to_controller::{
    OUTPUT_FLAG_LAST, OUTPUT_FLAG_LOCKSTEP, OUTPUT_FLAG_SAFE_STATE,
};
use fuzzloop_protocol::plant_to_recorder::{TELEMETRY_FLAG_HELD, TELEMETRY_FLAG_SAFE};
use fuzzloop_protocol::sequence::{CommandMatch, classify_command};
use fuzzloop_protocol::services::DESCRIPTOR_RESEND_PERIOD_MS;
use fuzzloop_protocol::{
    Command, MAX_OUTPUTS, MAX_STATES, PlantDescriptor, PlantOutput, Telemetry,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::{SafeCommand, WaitStrategy};
use fuzzloop_rt::latency::{LatencySet, PhaseId};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::{StatusBoard, StatusUpdate};
use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};
use fuzzloop_transport::{PeerState, PlantTransport, TransportError, WaitPlan};

use super::files::{Aborted, PlantRows};
use crate::plant::PlantSim;

/// The latency phases the plant records, in this order.
pub const PLANT_PHASES: [&str; 3] = ["wake", "v_oneway", "control_delay"];

/// Reasons a command is rejected (never applied), as `plant.json`'s `rejected` names them: a
/// NaN or infinite v (`non_finite`), `n_inputs` outside 1..=MAX_INPUTS (`count_out_of_range`),
/// an unknown flag bit (`unknown_flags`), another check of `Command::check` (`invalid`),
/// `n_inputs` not the plant's (`wrong_count`), another run's id (`foreign_run`), a tick never
/// published (`future_seq`), a second command for a tick that has one (`duplicate`).
/// (The first four are [`fuzzloop_faults::CHECK_REASONS`].)
pub const REJECT_REASONS: [&str; 8] =
    fuzzloop_faults::reject_reasons!["wrong_count", "foreign_run", "future_seq", "duplicate"];
const WRONG_COUNT: usize = 4;
const FOREIGN_RUN: usize = 5;
const FUTURE_SEQ: usize = 6;
const DUPLICATE: usize = 7;

/// What to do with a received command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// It answers the current tick: apply it.
    Apply,
    /// The first answer to earlier tick j to arrive late: discard it, but time it.
    LateFirst(u64),
    /// Rejected, or a late answer to a tick already timed: discard it.
    Discard,
}

/// How many watchdog trips the plant keeps the details of (the count is exact beyond it; the
/// last slot always holds the latest trip).
pub const TRIPS_KEPT: usize = 8;

/// One trip of the plant's watchdog.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trip {
    /// The tick from which the safe command applied.
    pub tick: u64,
    /// The last tick whose command was valid (`None`: none yet).
    pub last_valid: Option<u64>,
    /// Ticks from the last valid command until the safe command applied (K, the watchdog).
    pub ticks_to_safe: u64,
    /// What the transport said about the controller.
    pub peer: PeerState,
    /// The tick at which a valid command answered again and the safe state ended.
    pub recovered: Option<u64>,
}

/// The plant's safe state while it lasts.
#[derive(Debug, Clone, Copy)]
struct Safe {
    /// The tick it began.
    since: u64,
    /// The command held when it began (the ramp's start).
    v0: [f64; MAX_OUTPUTS],
}

/// The ticker's late tolerance: a deadline that passed at most this long before the previous tick
/// ended is fired late instead of skipped, so a tick body that overruns by a few hundred
/// nanoseconds costs a late wake-up, not a lost period. 5 µs: far below the period, far above
/// the jitter of the end of a tick body.
pub const LATE_TOLERANCE_NS: u64 = 5_000;

/// How the real-time loop is set up.
#[derive(Debug, Clone, Copy)]
pub struct LoopTiming {
    /// T in ns.
    pub period_ns: u64,
    /// How long after t_k the command answering k is waited for (`command_deadline`·T).
    pub command_budget_ns: u64,
    /// `loop.spin_window` in ns.
    pub spin_window_ns: u64,
    /// How the plant waits for commands.
    pub wait: WaitStrategy,
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEnd {
    /// All N ticks ran.
    Finished,
    /// SIGINT/SIGTERM: the tick in progress was completed (real time) or abandoned (lockstep).
    Stopped,
    /// A state left ±bound or became non-finite, or the controller went away in lockstep.
    Aborted(Aborted),
}

/// The plant's loop state: everything the ticks touch, allocated before the first.
pub struct PlantLoop {
    /// The plant.
    pub plant: PlantSim,
    /// This run's id.
    pub run_id: u64,
    /// N.
    pub ticks: u64,
    /// T in seconds.
    pub period_s: f64,
    /// `run.bound`.
    pub bound: f64,
    /// The rows of plant.csv.
    pub rows: PlantRows,
    /// The latency phases of [`PLANT_PHASES`].
    pub latency: LatencySet,
    /// Ticks whose command was late (previous command held).
    pub late_commands: u64,
    /// Grid points skipped by the ticker.
    pub overruns: u64,
    /// Commands that arrived after their tick.
    pub stale_commands: u64,
    /// The latest tick whose late answer was timed: a tick is timed at most once.
    last_timed_late: Option<u64>,
    /// Rejected commands by [`REJECT_REASONS`], and the tick of the first.
    pub rejected: Rejections<{ REJECT_REASONS.len() }>,
    /// Tick 0's instant on the monotonic clock (real or virtual).
    pub start_ns: u64,
    /// The controller sent its last command (`COMMAND_FLAG_LAST`): from then on the plant holds
    /// its safe command (v = 0) without waiting.
    pub controller_done: bool,
    /// Watchdog trips (`controller_lost`): the count, the first [`TRIPS_KEPT`] − 1 and the
    /// latest.
    pub trips: TripLog<Trip, TRIPS_KEPT>,
    /// The controllers that answered this plant's descriptor, in order (at most 8 kept).
    pub controller_ids: [u64; 8],
    /// How many of `controller_ids` are set.
    pub n_controllers: usize,
    /// K, `loop.watchdog_ticks`; 0 = off (lockstep, or not armed).
    watchdog_ticks: u64,
    safe_command: SafeCommand,
    /// The descriptor, re-sent while the plant is in its safe state.
    descriptor: Option<PlantDescriptor>,
    /// Consecutive ticks without a valid command.
    misses: u64,
    last_valid: Option<u64>,
    last_applied_seq: Option<u64>,
    safe: Option<Safe>,
    /// The question about the controller of the latest trip, while unanswered.
    peer: PeerInquiry,
    board: StatusBoard,
    status_every: u64,
    ids: [PhaseId; 3],
    n: usize,
    y: [f64; MAX_OUTPUTS],
    x: [f64; MAX_STATES],
    v: [f64; MAX_OUTPUTS],
    u: [f64; MAX_OUTPUTS],
}

impl PlantLoop {
    /// Allocates everything for `ticks` ticks.
    pub fn new(
        plant: PlantSim,
        run_id: u64,
        ticks: u64,
        period_s: f64,
        bound: f64,
        board: StatusBoard,
    ) -> Result<Self, fuzzloop_rt::RtError> {
        let n = plant.n_inputs();
        let rows = PlantRows::new(n, plant.state_len(), ticks as usize);
        let latency = LatencySet::new(
            &PLANT_PHASES,
            fuzzloop_rt::latency::DEFAULT_MAX_NS,
            ticks as usize + 16,
        )?;
        let id = |name| latency.id(name).expect("phase named in PLANT_PHASES");
        let ids = [id("wake"), id("v_oneway"), id("control_delay")];
        Ok(PlantLoop {
            plant,
            run_id,
            ticks,
            period_s,
            bound,
            rows,
            latency,
            late_commands: 0,
            overruns: 0,
            stale_commands: 0,
            last_timed_late: None,
            rejected: Rejections::new(REJECT_REASONS),
            start_ns: 0,
            controller_done: false,
            trips: TripLog::default(),
            controller_ids: [0; 8],
            n_controllers: 0,
            watchdog_ticks: 0,
            safe_command: SafeCommand::Zero,
            descriptor: None,
            misses: 0,
            last_valid: None,
            last_applied_seq: None,
            safe: None,
            peer: PeerInquiry::default(),
            board,
            status_every: ((1.0 / period_s).round() as u64).max(1),
            ids,
            n,
            y: [0.0; MAX_OUTPUTS],
            x: [0.0; MAX_STATES],
            v: [0.0; MAX_OUTPUTS],
            u: [0.0; MAX_OUTPUTS],
        })
    }

    /// Arms the watchdog for the real-time loop: K = `watchdog_ticks` (0 = off), the safe
    /// command, and the descriptor to re-send while safe. Not armed, the plant only holds.
    pub fn set_watchdog(
        &mut self,
        watchdog_ticks: u32,
        safe_command: SafeCommand,
        descriptor: PlantDescriptor,
    ) {
        self.watchdog_ticks = u64::from(watchdog_ticks);
        self.safe_command = safe_command;
        self.descriptor = Some(descriptor);
    }

    /// Notes a controller that answered the descriptor (the handshake's, or a later one).
    /// Returns false when it was known already.
    pub fn note_controller(&mut self, id: u64) -> bool {
        if self.controller_ids[..self.n_controllers].contains(&id) {
            return false;
        }
        if self.n_controllers < self.controller_ids.len() {
            self.controller_ids[self.n_controllers] = id;
            self.n_controllers += 1;
        }
        true
    }

    /// Whether the plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.safe.is_some()
    }

    fn t(&self, k: u64) -> f64 {
        k as f64 * self.period_s
    }

    /// The safe command of tick k into `v` (the safe state began at `s.since`): 0, or the ramp
    /// v0·max(0, 1 − (k − since + 1)/R) with R = the ramp's length in ticks.
    fn set_safe_v(&mut self, k: u64) {
        let Some(s) = self.safe else { return };
        let n = self.n;
        match self.safe_command {
            SafeCommand::Zero => self.v[..n].fill(0.0),
            SafeCommand::Ramp { ramp } => {
                let r = (ramp.as_secs_f64() / self.period_s).round().max(1.0);
                let f = (1.0 - (k - s.since + 1) as f64 / r).max(0.0);
                for (v, v0) in self.v[..n].iter_mut().zip(&s.v0[..n]) {
                    *v = v0 * f;
                }
            }
        }
    }

    /// The watchdog after tick k's wait: `held` = no valid command came. Leaves the safe state
    /// on a valid command; counts misses; enters the safe state at the K-th; sets the safe
    /// command while safe. Returns true at the tick it trips.
    #[inline]
    fn watchdog(&mut self, k: u64, held: bool) -> bool {
        if !held {
            if self.safe.take().is_some()
                && let Some(t) = self.trips.latest_mut()
            {
                t.recovered = Some(k);
            }
            self.misses = 0;
            self.last_valid = Some(k);
            return false;
        }
        if self.watchdog_ticks == 0 || self.controller_done {
            return false;
        }
        self.misses += 1;
        let mut tripped = false;
        if self.safe.is_none() && self.misses >= self.watchdog_ticks {
            self.safe = Some(Safe {
                since: k,
                v0: self.v,
            });
            self.trips.push(Trip {
                tick: k,
                last_valid: self.last_valid,
                ticks_to_safe: self.last_valid.map_or(k + 1, |j| k - j),
                peer: PeerState::Unknown,
                recovered: None,
            });
            tripped = true;
        }
        if self.safe.is_some() {
            self.set_safe_v(k);
        }
        tripped
    }

    /// After the tick at which the watchdog tripped: say so, and ask the transport whether the
    /// controller is dead or only slow (answered off the loop thread; see
    /// [`poll_peer`](Self::poll_peer)).
    fn on_trip<T: PlantTransport>(&mut self, t: &mut T, k: u64) {
        let slot = self.trips.latest_slot().unwrap_or(0);
        eprintln!(
            "plant-daemon: controller_lost at tick {k} (t = {:.3} s): no valid command for {} ticks; safe command {} applied",
            self.t(k),
            self.watchdog_ticks,
            self.safe_label()
        );
        if let Err(e) = self.peer.ask(slot, || t.ask_peer_state()) {
            eprintln!("plant-daemon: cannot ask whether the controller is dead: {e}");
        }
    }

    /// In the slack after a tick: the transport's answer to the last peer question, if it came.
    fn poll_peer<T: PlantTransport>(&mut self, t: &mut T) -> Result<(), TransportError> {
        if let Some(a) = self.peer.poll(|| t.poll_peer_state())? {
            if let Some(tr) = self.trips.get_mut(a.slot) {
                tr.peer = a.peer;
            }
            eprintln!(
                "plant-daemon: the controller is {} (iceoryx2's dead-node detection answered in {:.1} ms)",
                a.peer, a.took_ms
            );
        }
        Ok(())
    }

    /// After the loop: waits (at most 1 s) for a peer answer still pending, for the report.
    pub fn settle<T: PlantTransport>(&mut self, t: &mut T) -> Result<(), TransportError> {
        let until = fuzzloop_rt::clock::monotonic_ns() + 1_000_000_000;
        while self.peer.is_pending() && fuzzloop_rt::clock::monotonic_ns() < until {
            self.poll_peer(t)?;
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        Ok(())
    }

    fn safe_label(&self) -> String {
        match self.safe_command {
            SafeCommand::Zero => "zero".to_string(),
            SafeCommand::Ramp { ramp } => format!(
                "ramp to zero over {}",
                fuzzloop_rt::duration::format_duration(ramp)
            ),
        }
    }

    /// While safe, every `DESCRIPTOR_RESEND_PERIOD_MS`: re-send the descriptor (and refresh, so
    /// that a controller started by hand receives it), and note the hellos of new controllers.
    fn while_safe<T: PlantTransport>(&mut self, t: &mut T, k: u64) -> Result<(), TransportError> {
        let Some(s) = self.safe else { return Ok(()) };
        let every =
            ((DESCRIPTOR_RESEND_PERIOD_MS as f64 * 1e-3 / self.period_s).round() as u64).max(1);
        if !(k - s.since).is_multiple_of(every) {
            return Ok(());
        }
        if let Some(d) = self.descriptor {
            t.publish_descriptor(&d)?;
            t.refresh()?;
        }
        while let Some(h) = t.receive_hello()? {
            if h.accepts(self.run_id) && self.note_controller(h.controller_id) {
                eprintln!(
                    "plant-daemon: controller {:#018x} answered the descriptor at tick {k}",
                    h.controller_id
                );
            }
        }
        Ok(())
    }

    /// y_k and x_k (before advancing) into the scratch buffers.
    #[inline]
    fn read_plant(&mut self) {
        let n = self.n;
        self.plant.output(&mut self.y[..n]);
        let s = self.plant.state();
        self.x[..s.len()].copy_from_slice(s);
    }

    /// Classifies a received command for tick k, and counts the ones not to apply.
    #[inline]
    fn accept(&mut self, cmd: &Command, k: u64) -> Verdict {
        match self.classify(cmd, k) {
            Ok(v) => v,
            Err(reason) => {
                self.rejected.reject(reason, k, self.t(k));
                Verdict::Discard
            }
        }
    }

    /// The [`Verdict`] on a command for tick k (a late answer counted as stale), or
    /// `Err(reason)`: rejected, for the [`REJECT_REASONS`] index.
    #[inline]
    fn classify(&mut self, cmd: &Command, k: u64) -> Result<Verdict, usize> {
        if let Err(e) = cmd.check() {
            return Err(fuzzloop_faults::check_reason(&e));
        }
        if cmd.n_inputs as usize != self.n {
            return Err(WRONG_COUNT);
        }
        // A second command for the tick whose command was applied: seen at a later tick, the
        // echo rule alone would take it for a late answer.
        if cmd.run_id == self.run_id && Some(cmd.seq) == self.last_applied_seq {
            return Err(DUPLICATE);
        }
        match classify_command(cmd, self.run_id, Some(k), false) {
            CommandMatch::Current => {
                self.last_applied_seq = Some(k);
                Ok(Verdict::Apply)
            }
            CommandMatch::Late { .. } => {
                self.stale_commands += 1;
                if self.last_timed_late.is_none_or(|j| cmd.seq > j) {
                    self.last_timed_late = Some(cmd.seq);
                    Ok(Verdict::LateFirst(cmd.seq))
                } else {
                    Ok(Verdict::Discard)
                }
            }
            CommandMatch::ForeignRun => Err(FOREIGN_RUN),
            CommandMatch::Future => Err(FUTURE_SEQ),
            CommandMatch::Duplicate => Err(DUPLICATE),
        }
    }

    /// Applies the held command over [t_k, t_{k+1}], stores the row, publishes telemetry and
    /// checks the state. `x`/`y` hold tick k's values (from [`read_plant`](Self::read_plant)).
    #[inline]
    fn finish_tick<T: PlantTransport>(
        &mut self,
        t: &mut T,
        k: u64,
        held: bool,
    ) -> Result<Option<Aborted>, TransportError> {
        let n = self.n;
        let ns = self.plant.state_len();
        let t_k = self.t(k);
        self.plant
            .advance(t_k, self.period_s, &self.v[..n], &mut self.u[..n]);
        self.rows.push(
            k,
            t_k,
            &self.y[..n],
            &self.x[..ns],
            &self.v[..n],
            &self.u[..n],
            held,
        );
        let mut tel = Telemetry {
            run_id: self.run_id,
            seq: k,
            t_plant_s: t_k,
            n_states: ns as u32,
            n_inputs: n as u32,
            flags: if held { TELEMETRY_FLAG_HELD } else { 0 }
                | if self.safe.is_some() {
                    TELEMETRY_FLAG_SAFE
                } else {
                    0
                },
            ..Default::default()
        };
        tel.x[..ns].copy_from_slice(&self.x[..ns]);
        tel.v[..n].copy_from_slice(&self.v[..n]);
        tel.u[..n].copy_from_slice(&self.u[..n]);
        t.publish_telemetry(&tel)?;
        Ok(self.check_state(self.t(k + 1)))
    }

    /// `Some(Aborted)` when a state is not finite or beyond ±bound. Allocates only then.
    fn check_state(&self, t_s: f64) -> Option<Aborted> {
        let bound = self.bound;
        let x = self.plant.state();
        let i = x.iter().position(|v| !v.is_finite() || v.abs() > bound)?;
        let name = self.plant.state_names()[i].clone();
        let reason = if x[i].is_finite() {
            format!(
                "plant state {name} = {:e} is outside ±{bound:e} (run.bound)",
                x[i]
            )
        } else {
            format!("plant state {name} is not finite ({})", x[i])
        };
        Some(Aborted { reason, t_s })
    }

    /// Once a second, in the slack after the tick: the p99s so far and the counters onto the
    /// status board (quantiles are computed here; formatting is the printer thread's), and the
    /// descriptor publisher's connections updated, so that a controller started later still
    /// receives the descriptor (PROTOCOL.md, section 3).
    fn once_a_second<T: PlantTransport>(&self, t: &mut T, k: u64) -> Result<(), TransportError> {
        if !(k + 1).is_multiple_of(self.status_every) {
            return Ok(());
        }
        t.refresh()?;
        let mut p99 = [0u64; 3];
        self.latency.quantiles_into(&self.ids, 0.99, &mut p99);
        self.board.publish(&StatusUpdate {
            tick: k,
            t_s: self.t(k),
            p99_ns: &p99,
            late_commands: self.late_commands,
            overruns: self.overruns,
        });
        Ok(())
    }

    /// The trips kept, in order.
    pub fn trips_kept(&self) -> impl Iterator<Item = &Trip> {
        self.trips.kept()
    }

    fn trip_text(&self, tr: &Trip) -> String {
        let since = match tr.last_valid {
            Some(j) => format!("since tick {j}"),
            None => "since the start".to_string(),
        };
        let end = match tr.recovered {
            Some(r) => format!("recovered at tick {r} (t = {:.3} s)", self.t(r)),
            None => "not recovered by the end of the run".to_string(),
        };
        format!(
            "tick {} (t = {:.3} s): no valid command {since}; safe command {} after {} ticks; the controller is {}; {end}",
            tr.tick,
            self.t(tr.tick),
            self.safe_label(),
            tr.ticks_to_safe,
            tr.peer
        )
    }

    /// plant.json's `watchdog`: every trip kept, with the controller's state.
    pub fn watchdog_report(&self) -> Vec<serde_json::Value> {
        self.trips_kept()
            .map(|tr| {
                serde_json::json!({
                    "tick": tr.tick,
                    "t_s": self.t(tr.tick),
                    "last_valid_tick": tr.last_valid,
                    "ticks_to_safe": tr.ticks_to_safe,
                    "peer": tr.peer.label(),
                    "peer_detail": tr.peer.to_string(),
                    "recovered_tick": tr.recovered,
                })
            })
            .collect()
    }

    /// The `faults` of plant.json, one entry per kind: `bad_sample` (rejected commands, counts
    /// per reason in the detail) and `controller_lost` (watchdog trips).
    pub fn faults(&self) -> Vec<serde_json::Value> {
        let bad = self.rejected.fault("commands rejected and never applied");
        let lost = self.trips.fault(
            "controller_lost",
            self.trips_kept().map(|t| t.ticks_to_safe).max(),
            |t| (t.tick, self.t(t.tick)),
            |t| self.trip_text(t),
        );
        bad.into_iter().chain(lost).collect()
    }

    fn output(&self, k: u64, deadline_ns: u64, flags: u32) -> PlantOutput {
        let flags = flags
            | if self.safe.is_some() {
                OUTPUT_FLAG_SAFE_STATE
            } else {
                0
            };
        let mut y = PlantOutput {
            run_id: self.run_id,
            seq: k,
            t_plant_s: self.t(k),
            t_pub_ns: 0,
            deadline_ns,
            n_outputs: self.n as u32,
            flags,
            y: [0.0; MAX_OUTPUTS],
        };
        y.y[..self.n].copy_from_slice(&self.y[..self.n]);
        y
    }

    /// The real-time loop (see the module docs). `first_tick_ns` is tick 0's deadline.
    pub fn run_realtime<T: PlantTransport>(
        &mut self,
        t: &mut T,
        timing: &LoopTiming,
        first_tick_ns: u64,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        let plan = WaitPlan::new(timing.wait, std::time::Duration::ZERO);
        self.start_ns = first_tick_ns;
        let mut ticker = Ticker::new(first_tick_ns, timing.period_ns, OverrunPolicy::Skip)
            .map_err(|e| TransportError::Setup {
                what: "the ticker".into(),
                reason: e.to_string(),
            })?
            .with_late_tolerance(LATE_TOLERANCE_NS);
        let (wake, v_oneway, control_delay) = (self.ids[0], self.ids[1], self.ids[2]);
        let mut last_sent = false;
        while ticker.next_index() < self.ticks && !last_sent {
            let stopping = stop.requested();
            let tick = ticker.wait(&clock, timing.spin_window_ns);
            // Grid points the previous tick overran: integrated with the held command.
            let first = tick.index - tick.skipped;
            for j in first..tick.index.min(self.ticks) {
                self.overruns += 1;
                self.read_plant();
                // A skipped tick has no valid command either: it counts, so that the safe state
                // is never more than K ticks away from the last valid command.
                let tripped = self.watchdog(j, true);
                if let Some(a) = self.finish_tick(t, j, true)? {
                    return Ok(LoopEnd::Aborted(a));
                }
                if tripped {
                    self.on_trip(t, j);
                }
            }
            let k = tick.index;
            if k >= self.ticks {
                break;
            }
            self.latency
                .record(wake, tick.deadline_ns, tick.lateness_ns());
            self.read_plant();
            last_sent = stopping || k + 1 == self.ticks;
            let mut y = self.output(
                k,
                tick.deadline_ns,
                if last_sent { OUTPUT_FLAG_LAST } else { 0 },
            );
            y.t_pub_ns = clock.now_ns();
            t.publish_output(&y)?;

            let mut held = true;
            if !self.controller_done {
                let due_ns = tick.deadline_ns + timing.command_budget_ns;
                loop {
                    let r = t.wait_command(&clock, &plan, y.t_pub_ns, due_ns)?;
                    let Some(cmd) = r.value else { break };
                    let verdict = self.accept(&cmd, k);
                    if let Verdict::LateFirst(j) = verdict {
                        // A late answer to tick j < k, discarded (tick j held its previous
                        // command): timed all the same, from t_j to now, so that the
                        // control delay's tail shows the late ticks and not only the timely.
                        let t_j = ticker.deadline_ns(j);
                        self.latency
                            .record(control_delay, t_j, r.at_ns.saturating_sub(t_j));
                    }
                    if verdict == Verdict::Apply {
                        self.latency.record(
                            v_oneway,
                            tick.deadline_ns,
                            r.at_ns.saturating_sub(cmd.t_pub_ns),
                        );
                        self.latency.record(
                            control_delay,
                            tick.deadline_ns,
                            r.at_ns - tick.deadline_ns,
                        );
                        self.v[..self.n].copy_from_slice(&cmd.v[..self.n]);
                        self.controller_done = cmd.flags & COMMAND_FLAG_LAST != 0;
                        held = false;
                        break;
                    }
                }
            } else {
                self.v.fill(0.0);
            }
            if held {
                self.late_commands += 1;
            }
            let tripped = self.watchdog(k, held);
            if let Some(a) = self.finish_tick(t, k, held)? {
                return Ok(LoopEnd::Aborted(a));
            }
            if tripped {
                self.on_trip(t, k);
            }
            self.poll_peer(t)?;
            self.while_safe(t, k)?;
            self.once_a_second(t, k)?;
            // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
            t.idle()?;
        }
        if !last_sent {
            // The ticker skipped past the last tick: still tell the controller the run is over.
            self.read_plant();
            let k = self.ticks;
            let mut y = self.output(k, ticker.deadline_ns(k), OUTPUT_FLAG_LAST);
            y.t_pub_ns = clock.now_ns().max(y.deadline_ns);
            t.publish_output(&y)?;
        }
        Ok(
            if stop.requested() && (self.rows.len() as u64) < self.ticks {
                LoopEnd::Stopped
            } else {
                LoopEnd::Finished
            },
        )
    }

    /// The lockstep loop (see the module docs).
    pub fn run_lockstep<T: PlantTransport>(
        &mut self,
        t: &mut T,
        period_ns: u64,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        let plan = WaitPlan::new(WaitStrategy::Blocking, std::time::Duration::ZERO);
        let slice_ns = 100_000_000;
        self.start_ns = clock.now_ns();
        let (v_oneway, control_delay) = (self.ids[1], self.ids[2]);
        for k in 0..self.ticks {
            let stopping = stop.requested();
            let last = stopping || k + 1 == self.ticks;
            let deadline_ns = self.start_ns + k * period_ns;
            self.read_plant();
            let flags = OUTPUT_FLAG_LOCKSTEP | if last { OUTPUT_FLAG_LAST } else { 0 };
            let mut y = self.output(k, deadline_ns, flags);
            y.t_pub_ns = clock.now_ns();
            t.publish_output(&y)?;
            let mut held = self.controller_done;
            if self.controller_done {
                self.v.fill(0.0);
            }
            while !self.controller_done {
                let now = clock.now_ns();
                let r = t.wait_command(&clock, &plan, now, now + slice_ns)?;
                match r.value {
                    Some(cmd) => {
                        // Lockstep has no deadlines to be late for: a late answer is only
                        // counted, not timed.
                        if self.accept(&cmd, k) == Verdict::Apply {
                            self.latency.record(
                                v_oneway,
                                deadline_ns,
                                r.at_ns.saturating_sub(cmd.t_pub_ns),
                            );
                            self.latency
                                .record(control_delay, deadline_ns, r.at_ns - y.t_pub_ns);
                            self.v[..self.n].copy_from_slice(&cmd.v[..self.n]);
                            self.controller_done = cmd.flags & COMMAND_FLAG_LAST != 0;
                            held = false;
                            break;
                        }
                    }
                    None => {
                        if stop.requested() {
                            return Ok(LoopEnd::Stopped);
                        }
                        if !t.peer_present()? {
                            return Ok(LoopEnd::Aborted(Aborted {
                                reason: format!(
                                    "controller_gone: the controller left the loop while tick {k} waited for its command"
                                ),
                                t_s: self.t(k),
                            }));
                        }
                    }
                }
            }
            if held {
                self.late_commands += 1;
            }
            if let Some(a) = self.finish_tick(t, k, held)? {
                return Ok(LoopEnd::Aborted(a));
            }
            self.once_a_second(t, k)?;
            // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
            t.idle()?;
            if stopping {
                return Ok(LoopEnd::Stopped);
            }
        }
        Ok(LoopEnd::Finished)
    }
}
