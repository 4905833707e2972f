//! The plant end of a loop: any [`PlantModel`] (plant-daemon's simulated plant) plugged into the
//! runtime as a [`Role`]. The plant owns the clock; the model gives the step (advance over one
//! period with the command held), its state and outputs; the rows, the telemetry, the checks of
//! the commands, the watchdog and the safe state are the end's.
//!
//! Real time, tick k (deadline t_k = start + k·T on the drift-free [`Ticker`], policy `Skip`):
//!
//! 1. wake at t_k (sleep, then spin for `loop.spin_window`); record `wake` = woke − t_k. If the
//!    ticker skipped grid points (the previous tick overran them), integrate each of them first
//!    with the held command (a row with `late = 1`), and count them in `overruns`;
//! 2. read y_k, publish `PlantOutput{seq: k, deadline_ns: t_k, t_pub_ns: now, ..}`;
//! 3. wait for the command answering k until t_k + `command_deadline`·T. A command that fails its
//!    checks or the echo rules is rejected and counted, never applied; one for an earlier tick is
//!    stale and discarded, but the first late answer to tick j is timed (`control_delay` =
//!    receive − t_j), so that the delay's tail holds the late ticks, not only the timely. On
//!    arrival record `v_oneway` = receive − cmd.t_pub_ns and `control_delay` = receive − t_k;
//!    Under injected delays (`--inject delay-*`, `jitter-*`) or `loop.late_policy =
//!    "apply-next"` the wait goes through the delay line instead (`PlantRole::await_delayed`:
//!    each command is released at its receipt plus its injected delays, and the tick applies
//!    its own answer if released by the deadline, or under `apply-next` the newest released;
//!    docs/tolerance.md, "Real time");
//! 4. no valid command in time: hold the previous one, count the tick in `late_commands`. The
//!    **watchdog** counts such ticks: at the K-th in a row (`loop.watchdog_ticks`) the plant
//!    applies its safe command (`loop.safe_command`: v = 0, or a linear ramp from the last command
//!    to 0) and stays safe — outputs flagged `OUTPUT_FLAG_SAFE_STATE`, telemetry
//!    `TELEMETRY_FLAG_SAFE` — until a valid command answers again. At the trip it asks the
//!    transport whether the controller is dead or only slow; while safe it re-sends its
//!    descriptor every `DESCRIPTOR_RESEND_PERIOD_MS` and notes the hellos of new controllers.
//!    Skipped ticks count too: the safe state is never more than K ticks after the last valid
//!    command;
//! 5. advance the plant over [t_k, t_{k+1}] with v held through the dead zone, store the row,
//!    publish telemetry, check the state against `run.bound`, and note what was applied
//!    ([`applied_over`]: new, held, safe or none, the command's seq and the episode's first
//!    tick), which sample k + 1 reports (protocol v2, PROTOCOL.md §7).
//!
//! The descriptor announces the safe rule (`loop.safe_command`: zero, or a ramp over R ticks).
//!
//! Lockstep: the same steps without a clock or deadline: y_{k+1} is published as soon as command
//! k is applied; the wait blocks in 100 ms slices, checking SIGINT/SIGTERM and whether the
//! controller is still there. `deadline_ns` is on a virtual grid start + k·T, `wake` is not
//! recorded, and `control_delay` runs from the publish of y_k.
//!
//! Nothing here allocates, locks or prints per tick; a watchdog trip (a fault) prints a line.

use crate::files::{Injected, PlantFields, PlantTrip};
use crate::handshake::{PlantEnd, plant_side};
use crate::loop_core::bound_abort;
use crate::model::PlantModel;
use crate::{LoopCore, LoopEnd, Plan, Role, Trip};
use fuzzloop_faults::inject::{LateQueue, ReleaseQueue};
use fuzzloop_faults::{AbortReason, Aborted, Fault, FaultKind};
use fuzzloop_protocol::controller_to_plant::COMMAND_FLAG_LAST;
use fuzzloop_protocol::handshake::Mismatch;
use fuzzloop_protocol::plant_to_controller::{
    DESCRIPTOR_FLAG_LOCKSTEP, DESCRIPTOR_FLAG_TELEMETRY, OUTPUT_FLAG_LAST, OUTPUT_FLAG_LOCKSTEP,
    OUTPUT_FLAG_SAFE_STATE,
};
use fuzzloop_protocol::plant_to_recorder::{TELEMETRY_FLAG_HELD, TELEMETRY_FLAG_SAFE};
use fuzzloop_protocol::sequence::{CommandMatch, classify_command};
use fuzzloop_protocol::services::DESCRIPTOR_RESEND_PERIOD_MS;
use fuzzloop_protocol::{
    AppliedCommand, AppliedKind, Command, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PROTOCOL_VERSION,
    PlantDescriptor, PlantOutput, SafeRule, Telemetry, encode_name,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock, monotonic_ns};
use fuzzloop_rt::config::{ConfigError, LatePolicy, SafeCommand, WaitStrategy};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};
use fuzzloop_transport::select::AnyPlant;
use fuzzloop_transport::{PeerClock, PeerState, PlantTransport, TransportError, WaitPlan};
use std::time::Duration;

/// The latency phases the plant records, in this order.
pub const PLANT_PHASES: [&str; 3] = ["wake", "v_oneway", "control_delay"];
/// plant.csv's flag columns (docs/files.md): `late`, the tick held its previous command because
/// the command answering it was late (counted in `late_commands`); `skipped`, the grid point was
/// overrun and integrated afterwards with the held command (counted in `overruns`).
pub const PLANT_FLAGS: [&str; 2] = ["late", "skipped"];
/// The bit of `late` in a row's flags.
pub const FLAG_LATE: u64 = 1;
/// The bit of `skipped` in a row's flags.
pub const FLAG_SKIPPED: u64 = 2;
const WAKE: usize = 0;
const V_ONEWAY: usize = 1;
const CONTROL_DELAY: usize = 2;

/// Reasons a command is rejected (never applied), as `plant.json`'s `rejected` names them: the
/// four of [`fuzzloop_faults::CHECK_REASONS`], then `n_inputs` not the plant's (`wrong_count`),
/// another run's id (`foreign_run`), a tick never published (`future_seq`), a second command for
/// a tick that has one (`duplicate`).
pub const REJECT_REASONS: [&str; 8] =
    fuzzloop_faults::reject_reasons!["wrong_count", "foreign_run", "future_seq", "duplicate"];
const WRONG_COUNT: usize = 4;
const FOREIGN_RUN: usize = 5;
const FUTURE_SEQ: usize = 6;
const DUPLICATE: usize = 7;

/// The ticker's late tolerance: a deadline that passed at most this long before the previous
/// tick ended is fired late instead of skipped (far below the period, far above the jitter of
/// the end of a tick body).
pub const LATE_TOLERANCE_NS: u64 = 5_000;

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

/// One trip of the plant's watchdog (`controller_lost`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeTrip {
    /// The tick from which the safe command applied.
    pub tick: u64,
    /// The last tick whose command was valid (`None`: none yet).
    pub last_valid: Option<u64>,
    /// Ticks from the last valid command until the safe command applied.
    pub ticks_to_safe: u64,
    /// What the transport said about the controller.
    pub peer: PeerState,
    /// The tick at which a valid command answered again.
    pub recovered: Option<u64>,
    /// Commands that arrived after the last valid one and were rejected, up to the trip.
    pub rejected: u64,
}

impl Trip for SafeTrip {
    fn set_peer(&mut self, peer: PeerState) {
        self.peer = peer;
    }
    fn peer(&self) -> PeerState {
        self.peer
    }
    fn set_rejected(&mut self, n: u64) {
        self.rejected = n;
    }
    fn rejected(&self) -> u64 {
        self.rejected
    }
}

/// The plant's safe state while it lasts.
#[derive(Debug, Clone, Copy)]
struct Safe {
    since: u64,
    /// The command held when it began (the ramp's start).
    v0: [f64; MAX_INPUTS],
}

/// What the sample after tick k reports about it (PROTOCOL.md §7): `prev` is the report about
/// tick k − 1 ([`AppliedCommand::default`] before tick 0); `fresh`: a valid command answered
/// tick k in time; `safe`: the plant applied its safe command (or v = 0 after the controller's
/// last command); `held_seq`: the seq of the last command applied; `v`: the command applied over
/// the tick. A skipped (overrun) tick is not fresh: held, or safe.
#[inline]
pub fn applied_over(
    prev: &AppliedCommand,
    k: u64,
    fresh: bool,
    safe: bool,
    held_seq: Option<u64>,
    v: &[f64],
) -> AppliedCommand {
    let mut a = AppliedCommand::default();
    let n = v.len().min(MAX_INPUTS);
    a.v[..n].copy_from_slice(&v[..n]);
    if fresh {
        a.kind = AppliedKind::New;
        a.seq = Some(k);
        return a;
    }
    // The episode of ticks without a fresh command began at the first of them.
    a.episode_start = Some(prev.episode_start.unwrap_or(k));
    (a.kind, a.seq) = match (safe, held_seq) {
        (true, _) => (AppliedKind::Safe, None),
        (false, Some(s)) => (AppliedKind::Held, Some(s)),
        (false, None) => (AppliedKind::None, None),
    };
    a
}

/// The plant role: the plant, its descriptor, and its loop's own state.
pub struct PlantRole<M: PlantModel> {
    plan: Plan,
    /// The plant.
    pub plant: M,
    /// How long the plant waits for a controller to answer its descriptor
    /// (`--controller-timeout`; [`DEFAULT_CONTROLLER_TIMEOUT`]).
    pub controller_timeout: Duration,
    /// This run's id.
    pub run_id: u64,
    descriptor: PlantDescriptor,
    state_names: Vec<String>,
    /// Commands that arrived after their tick.
    pub stale_commands: u64,
    last_timed_late: Option<u64>,
    /// The controller sent its last command (`COMMAND_FLAG_LAST`): from then on the plant holds
    /// v = 0 without waiting.
    pub controller_done: bool,
    controller_ids: Vec<u64>,
    /// K; 0 = off (lockstep, or not armed).
    watchdog_ticks: u64,
    misses: u64,
    last_valid: Option<u64>,
    last_applied_seq: Option<u64>,
    safe: Option<Safe>,
    /// The safe command, as the descriptor announces it.
    safe_rule: SafeRule,
    /// What the plant applied over the last tick, for the next sample.
    applied: AppliedCommand,
    /// What `--inject` did here.
    injected: Injected,
    /// `loop.late_policy = "apply-next"` in lockstep: the commands in flight, as virtual time
    /// keeps them.
    late: LateQueue,
    /// The real-time loop under injected delays or `apply-next`: the commands received, each
    /// released at its receipt plus its injected delays ([`ReleaseQueue`]).
    line: Option<ReleaseQueue>,
    /// `apply-next`: ticks that applied the answer to an earlier tick.
    applied_late: u64,
    n: usize,
    y: [f64; MAX_OUTPUTS],
    x: [f64; MAX_STATES],
    v: [f64; MAX_INPUTS],
    u: [f64; MAX_INPUTS],
}

/// How long a plant waits for a controller by default: as long as a controller waits for a
/// plant (`controller-daemon --plant-timeout`).
pub const DEFAULT_CONTROLLER_TIMEOUT: Duration = Duration::from_secs(30);

/// How many controller ids plant.json keeps.
const CONTROLLERS_KEPT: usize = 8;

impl<M: PlantModel> PlantRole<M> {
    /// The role for `plant` as `plan` says; checks the plant against the protocol's sizes
    /// (naming `plant.model`) and draws the run id.
    pub fn new(plan: Plan, plant: M) -> Result<Self, ConfigError> {
        let run_id = fuzzloop_rt::process::random_u64();
        let period_ns = plan.period_ns;
        // The command deadline, strictly inside the period.
        let budget_ns = ((plan.loop_cfg.command_deadline * period_ns as f64).round() as u64)
            .clamp(1, period_ns.saturating_sub(1).max(1));
        let mut descriptor = descriptor(
            plant.name(),
            plant.orders(),
            run_id,
            period_ns,
            budget_ns,
            plan.loop_cfg.watchdog_ticks,
            plan.lockstep,
        )?;
        let safe_rule = match plan.loop_cfg.safe_command {
            SafeCommand::Zero => SafeRule::Zero,
            SafeCommand::Ramp { ramp } => SafeRule::ramp_of(ramp.as_secs_f64(), plan.period_s()),
        };
        descriptor.set_safe_rule(safe_rule);
        if plan.lockstep && !plan.schedule.is_empty() {
            // Injected faults in lockstep: the watchdog runs on the plant's ticks as in virtual
            // time, and the controller's gap rule needs its K.
            descriptor.watchdog_ticks = plan.loop_cfg.watchdog_ticks;
        }
        let late = LateQueue::new(plant.orders().len(), &plan.schedule);
        let line = if !plan.lockstep
            && (plan.schedule.max_delay_s() > 0.0
                || plan.loop_cfg.late_policy == LatePolicy::ApplyNext)
        {
            // The size was checked with the plan (`node::virtual_time_only`).
            ReleaseQueue::new(plant.orders().len(), &plan.schedule)
        } else {
            None
        };
        Ok(PlantRole {
            state_names: plant.state_names(),
            n: plant.orders().len(),
            plan,
            plant,
            controller_timeout: DEFAULT_CONTROLLER_TIMEOUT,
            run_id,
            descriptor,
            stale_commands: 0,
            last_timed_late: None,
            controller_done: false,
            controller_ids: Vec::with_capacity(CONTROLLERS_KEPT),
            watchdog_ticks: 0,
            misses: 0,
            last_valid: None,
            last_applied_seq: None,
            safe: None,
            safe_rule,
            applied: AppliedCommand::default(),
            injected: Injected::default(),
            late,
            line,
            applied_late: 0,
            y: [0.0; MAX_OUTPUTS],
            x: [0.0; MAX_STATES],
            v: [0.0; MAX_INPUTS],
            u: [0.0; MAX_INPUTS],
        })
    }

    /// The descriptor the plant announces itself with.
    pub fn descriptor(&self) -> &PlantDescriptor {
        &self.descriptor
    }

    /// Arms the watchdog for the real-time loop with K from the descriptor (0 in lockstep).
    pub fn arm_watchdog(&mut self) {
        self.watchdog_ticks = u64::from(self.descriptor.watchdog_ticks);
    }

    /// Notes a controller that answered the descriptor; false when it was known already.
    pub fn note_controller(&mut self, id: u64) -> bool {
        if self.controller_ids.contains(&id) {
            return false;
        }
        if self.controller_ids.len() < CONTROLLERS_KEPT {
            self.controller_ids.push(id);
        }
        true
    }

    /// Whether the plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.safe.is_some()
    }

    fn t(&self, k: u64) -> f64 {
        k as f64 * self.plan.period_s()
    }

    fn safe_label(&self) -> String {
        match self.plan.loop_cfg.safe_command {
            SafeCommand::Zero => "zero".to_string(),
            SafeCommand::Ramp { ramp } => format!(
                "ramp to zero over {}",
                fuzzloop_rt::duration::format_duration(ramp)
            ),
        }
    }

    /// The safe command of tick k into `v`: 0, or the ramp v0·max(0, 1 − (k − since + 1)/R) with
    /// R = the ramp's length in ticks (the rule the descriptor announces).
    fn set_safe_v(&mut self, k: u64) {
        let Some(s) = self.safe else { return };
        let n = self.n;
        self.safe_rule
            .command(k - s.since + 1, &s.v0[..n], &mut self.v[..n]);
    }

    /// What the plant applied over the last tick (the next sample reports it).
    pub fn applied(&self) -> &AppliedCommand {
        &self.applied
    }

    /// The watchdog after tick k's wait (`held`: no valid command came). Leaves the safe state
    /// on a valid command; enters it at the K-th miss; sets the safe command while safe. Returns
    /// the trip at the tick it trips.
    #[inline]
    fn watchdog(&mut self, core: &mut LoopCore<SafeTrip>, k: u64, held: bool) -> Option<SafeTrip> {
        if !held {
            if self.safe.take().is_some()
                && let Some(t) = core.trips.latest_mut()
            {
                t.recovered = Some(k);
            }
            self.misses = 0;
            self.last_valid = Some(k);
            return None;
        }
        if self.watchdog_ticks == 0 || self.controller_done {
            return None;
        }
        self.misses += 1;
        let mut tripped = None;
        if self.safe.is_none() && self.misses >= self.watchdog_ticks {
            self.safe = Some(Safe {
                since: k,
                v0: self.v,
            });
            tripped = Some(SafeTrip {
                tick: k,
                last_valid: self.last_valid,
                ticks_to_safe: self.last_valid.map_or(k + 1, |j| k - j),
                peer: PeerState::Unknown,
                recovered: None,
                rejected: 0,
            });
        }
        if self.safe.is_some() {
            self.set_safe_v(k);
        }
        tripped
    }

    /// After the tick the watchdog tripped at: say so and ask about the controller.
    fn on_trip<T: PlantTransport>(&self, t: &mut T, core: &mut LoopCore<SafeTrip>, trip: SafeTrip) {
        core.trip(
            trip,
            format_args!(
                "controller_lost at tick {} (t = {:.3} s): no valid command for {} ticks; safe command {} applied",
                trip.tick,
                self.t(trip.tick),
                self.watchdog_ticks,
                self.safe_label()
            ),
            || t.ask_peer_state(),
        );
    }

    /// While safe, every `DESCRIPTOR_RESEND_PERIOD_MS`: re-send the descriptor (and refresh, so
    /// that a controller started by hand receives it), and note the hellos of new controllers.
    fn while_safe<T: PlantTransport>(&mut self, t: &mut T, k: u64) -> Result<(), TransportError> {
        let Some(s) = self.safe else { return Ok(()) };
        let every = ((DESCRIPTOR_RESEND_PERIOD_MS as f64 * 1e-3 / self.plan.period_s()).round()
            as u64)
            .max(1);
        if !(k - s.since).is_multiple_of(every) {
            return Ok(());
        }
        t.publish_descriptor(&self.descriptor)?;
        t.refresh()?;
        self.note_hellos(t, k)
    }

    /// Notes the hellos that arrived (a controller restarted or replaced): in the safe state, and
    /// at the tick a valid command ends it.
    fn note_hellos<T: PlantTransport>(&mut self, t: &mut T, k: u64) -> Result<(), TransportError> {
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

    /// The [`Verdict`] on a command for tick k; a rejected one is counted.
    #[inline]
    fn accept(&mut self, core: &mut LoopCore<SafeTrip>, cmd: &Command, k: u64) -> Verdict {
        match self.classify(cmd, k) {
            Ok(v) => {
                if v == Verdict::Apply {
                    core.mark_valid();
                }
                v
            }
            Err(reason) => {
                core.reject(reason, k, self.t(k));
                Verdict::Discard
            }
        }
    }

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

    /// Applies the command over [t_k, t_{k+1}], stores the row, publishes telemetry and checks
    /// the state. `x`/`y` hold tick k's values (from [`read_plant`](Self::read_plant)).
    #[inline]
    fn finish_tick<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        k: u64,
        held: bool,
        flags: u64,
    ) -> Result<Option<Aborted>, TransportError> {
        let n = self.n;
        let ns = self.plant.state().len();
        let t_k = self.t(k);
        self.plant
            .advance(t_k, self.plan.period_s(), &self.v[..n], &mut self.u[..n]);
        self.applied = applied_over(
            &self.applied,
            k,
            !held,
            self.safe.is_some() || self.controller_done,
            self.last_applied_seq,
            &self.v[..n],
        );
        core.push_row(
            k,
            &[
                &[t_k],
                &self.y[..n],
                &self.x[..ns],
                &self.v[..n],
                &self.u[..n],
            ],
            flags,
            self.run_id,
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
        let names = &self.state_names;
        Ok(bound_abort(
            "plant",
            self.plant.state(),
            self.plan.bound,
            self.t(k + 1),
            |i| names[i].clone(),
        ))
    }

    /// Once a second: the status line, and the descriptor publisher's connections updated, so
    /// that a controller started later still receives the descriptor (PROTOCOL.md, section 3).
    fn once_a_second<T: PlantTransport>(
        &self,
        t: &mut T,
        core: &LoopCore<SafeTrip>,
        k: u64,
    ) -> Result<(), TransportError> {
        if core.status(k, self.t(k)) {
            t.refresh()?;
        }
        Ok(())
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
            n_inputs: self.n as u32,
            ..Default::default()
        };
        y.y[..self.n].copy_from_slice(&self.y[..self.n]);
        // What was applied over tick k − 1 (protocol v2).
        y.set_applied(&self.applied);
        y
    }

    /// A tick the watchdog may trip at: the tick's work, then the trip's line and question.
    #[inline]
    fn finish_and_watch<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        k: u64,
        held: bool,
        flags: u64,
    ) -> Result<Option<Aborted>, TransportError> {
        let tripped = self.watchdog(core, k, held);
        if let Some(a) = self.finish_tick(t, core, k, held, flags)? {
            return Ok(Some(a));
        }
        if let Some(trip) = tripped {
            self.on_trip(t, core, trip);
        }
        Ok(None)
    }

    /// `--inject` at tick k, before the sample: whether sample k is not published, because the
    /// plant is stalled or the sample is lost (counted).
    #[inline]
    fn inject_silent(&mut self, k: u64) -> bool {
        let s = &self.plan.schedule;
        if s.plant_stalled(k) {
            self.injected.plant_stalled += 1;
            true
        } else if s.drop_y(k) {
            self.injected.dropped_y += 1;
            true
        } else {
            false
        }
    }

    /// `--inject` on the command answering tick k, as it arrives: whether it is lost
    /// (`drop-v`), or late by its injected delays (`delay-*`, `jitter-*`, virtual time), and so
    /// not applied (counted).
    #[inline]
    fn inject_lost(&mut self, k: u64) -> bool {
        let s = &self.plan.schedule;
        if s.drop_v(k) {
            self.injected.dropped_v += 1;
            true
        } else if s.command_late(
            k,
            self.plan.loop_cfg.command_deadline * self.plan.period_s(),
        ) {
            self.injected.late_v += 1;
            true
        } else {
            false
        }
    }

    /// `loop.late_policy = "apply-next"`, on the command answering tick k as it arrives: lost
    /// (`drop-v`, counted), or into the queue of commands in flight (counted late if its delays
    /// miss its own deadline); [`LateQueue::pick`] then chooses what applies.
    #[inline]
    fn inject_queue(&mut self, k: u64, cmd: &Command) {
        let s = &self.plan.schedule;
        if s.drop_v(k) {
            self.injected.dropped_v += 1;
            return;
        }
        if s.command_late(
            k,
            self.plan.loop_cfg.command_deadline * self.plan.period_s(),
        ) {
            self.injected.late_v += 1;
        }
        self.late.push(k, &cmd.v[..self.n]);
    }

    /// The run's LAST sample, at tick `k`, when the tick that should have carried it published
    /// nothing (an injected stall or loss): the controller still learns that the run is over.
    fn publish_last<T: PlantTransport>(
        &mut self,
        t: &mut T,
        k: u64,
        deadline_ns: u64,
        flags: u32,
    ) -> Result<(), TransportError> {
        self.read_plant();
        let mut y = self.output(k, deadline_ns, flags | OUTPUT_FLAG_LAST);
        y.t_pub_ns = MonotonicClock.now_ns().max(y.deadline_ns);
        t.publish_output(&y)
    }

    /// Waits until `due_ns` for the command answering tick `k` (sample `y`, deadline
    /// `deadline_ns`): applies it, or discards what is late, foreign or old. Returns whether one
    /// was applied, and whether `--inject drop-v` lost it.
    fn await_command<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        ticker: &Ticker,
        plan: &WaitPlan,
        y: &PlantOutput,
        deadline_ns: u64,
        due_ns: u64,
    ) -> Result<(bool, bool), TransportError> {
        let clock = MonotonicClock;
        let k = y.seq;
        loop {
            let r = t.wait_command(&clock, plan, y.t_pub_ns, due_ns)?;
            let Some(cmd) = r.value else {
                return Ok((false, false));
            };
            match self.accept(core, &cmd, k) {
                Verdict::LateFirst(j) => {
                    // Discarded (tick j held its previous command), but timed from t_j.
                    let t_j = ticker.deadline_ns(j);
                    core.record(CONTROL_DELAY, t_j, r.at_ns.saturating_sub(t_j));
                }
                Verdict::Apply if self.inject_lost(k) => return Ok((false, true)),
                Verdict::Apply => {
                    record_v_oneway(core, t.peer_clock(), deadline_ns, r.at_ns, &cmd);
                    core.record(CONTROL_DELAY, deadline_ns, r.at_ns - deadline_ns);
                    self.apply(&cmd);
                    return Ok((true, false));
                }
                Verdict::Discard => {}
            }
        }
    }

    /// Tick k's wait through the delay line (real time, under injected delays or
    /// `apply-next`; docs/tolerance.md): every valid answer received until `due_ns`, to tick k
    /// or a late one to an earlier tick, goes into the line ([`Self::delay_command`]); the wait
    /// ends at `due_ns`, or once the answer to k is in. Then the pick ([`ReleaseQueue::pick`]):
    /// under `discard` the answer to k if released before `due_ns`, under `apply-next` the
    /// newest released by then. The plant does not wait for the release itself (its model
    /// integrates the whole tick once the command is known, as without delays; a spin or sleep
    /// to the release instant overran the ticks of a loaded machine): what is applied is decided
    /// by the release instants against the deadlines, never by when the plant looked. `v_oneway` and `control_delay` are timed to the release (so the
    /// injected delays show in them). Returns whether a command was applied, and whether the
    /// schedule accounts for the miss (the answer to k lost, or late by its injected delays).
    fn await_delayed<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        plan: &WaitPlan,
        y: &PlantOutput,
        deadline_ns: u64,
        due_ns: u64,
    ) -> Result<(bool, bool), TransportError> {
        let clock = MonotonicClock;
        let k = y.seq;
        loop {
            let r = t.wait_command(&clock, plan, y.t_pub_ns, due_ns)?;
            let Some(cmd) = r.value else { break };
            let i = match self.accept(core, &cmd, k) {
                Verdict::Apply => k,
                Verdict::LateFirst(j) => j,
                Verdict::Discard => continue,
            };
            self.delay_command(i, r.at_ns, &cmd);
            if i == k {
                break;
            }
        }
        let newest_only = self.plan.loop_cfg.late_policy != LatePolicy::ApplyNext;
        let n = self.n;
        let Some(line) = self.line.as_mut() else {
            return Ok((false, false));
        };
        let Some((i, release_ns, pub_ns)) = line.pick(k, due_ns, newest_only, &mut self.v[..n])
        else {
            let s = &self.plan.schedule;
            let deadline_s = self.plan.loop_cfg.command_deadline * self.plan.period_s();
            return Ok((false, s.drop_v(k) || s.command_late(k, deadline_s)));
        };
        let t_i = deadline_ns.saturating_sub((k - i) * self.plan.period_ns);
        core.record(V_ONEWAY, deadline_ns, release_ns.saturating_sub(pub_ns));
        core.record(CONTROL_DELAY, deadline_ns, release_ns.saturating_sub(t_i));
        if i != k {
            self.applied_late += 1;
        }
        Ok((true, false))
    }

    /// A valid answer to tick i received at `at_ns`, into the delay line: lost if `drop-v` says
    /// so (counted), else released at `at_ns` plus its injected delays (`delay-y` + `delay-v` and
    /// their jitters: the law's answer does not depend on when y_i reached it, so delaying the
    /// sample or the command by D gives the plant the same command at the same instant); counted
    /// late when those delays alone miss its own deadline, as virtual time counts it.
    #[inline]
    fn delay_command(&mut self, i: u64, at_ns: u64, cmd: &Command) {
        let s = &self.plan.schedule;
        if s.drop_v(i) {
            self.injected.dropped_v += 1;
            return;
        }
        let delay_s = s.y_delay_s(i) + s.v_delay_s(i);
        if delay_s > 0.0
            && s.command_late(
                i,
                self.plan.loop_cfg.command_deadline * self.plan.period_s(),
            )
        {
            self.injected.late_v += 1;
        }
        let release_ns = at_ns + (delay_s * 1e9).round() as u64;
        if let Some(line) = self.line.as_mut() {
            line.push(i, release_ns, cmd.t_pub_ns, &cmd.v[..self.n]);
        }
    }

    /// The real-time loop (see the module docs). `first_tick_ns` is tick 0's deadline.
    pub fn run_realtime<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        first_tick_ns: u64,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        let plan = WaitPlan::new(self.plan.loop_cfg.wait, std::time::Duration::ZERO);
        let budget_ns = self.descriptor.command_budget_ns;
        let spin_window_ns = fuzzloop_rt::clock::duration_ns(self.plan.loop_cfg.spin_window);
        let ticks = self.plan.ticks;
        core.start_ns = first_tick_ns;
        core.first_ns = first_tick_ns;
        let mut ticker = Ticker::new(first_tick_ns, self.plan.period_ns, OverrunPolicy::Skip)
            .map_err(|e| TransportError::Setup {
                what: "the ticker".into(),
                reason: e.to_string(),
            })?
            .with_late_tolerance(LATE_TOLERANCE_NS);
        let mut last_sent = false;
        while ticker.next_index() < ticks && !last_sent {
            let mut stopping = stop.requested();
            let tick = ticker.wait(&clock, spin_window_ns);
            // Grid points the previous tick overran: integrated with the held command. They
            // have no valid command either, so they count toward the watchdog. A stop request
            // ends the catch-up (each point can be a long integration): the next tick is the
            // last, at once.
            for j in tick.index - tick.skipped..tick.index.min(ticks) {
                if stop.requested() {
                    stopping = true;
                    break;
                }
                let flags = if self.plan.schedule.plant_stalled(j) {
                    self.injected.plant_stalled += 1;
                    0
                } else {
                    core.overruns += 1;
                    FLAG_SKIPPED
                };
                self.read_plant();
                if let Some(a) = self.finish_and_watch(t, core, j, true, flags)? {
                    return Ok(LoopEnd::Aborted(a));
                }
            }
            let k = tick.index;
            if k >= ticks {
                break;
            }
            if let Some(end) = self.plan.schedule.plant_stall_end(k) {
                // `--inject stall-plant`: the plant really stops, publishing and reading nothing,
                // until the stall's end; then, as after a real stall of the process, the ticker
                // skips the stalled grid points and they are integrated above (held for K
                // ticks, then safe).
                self.injected.plant_stalled += 1;
                self.read_plant();
                if let Some(a) = self.finish_and_watch(t, core, k, true, 0)? {
                    return Ok(LoopEnd::Aborted(a));
                }
                crate::loop_core::stall_until(&clock, ticker.deadline_ns(end.min(ticks)), stop);
                continue;
            }
            core.record(WAKE, tick.deadline_ns, tick.lateness_ns());
            self.read_plant();
            last_sent = stopping || k + 1 == ticks;
            // `--inject drop-y`: the sample is lost; no command can answer it.
            let lost_y = self.inject_silent(k);
            let mut y = self.output(
                k,
                tick.deadline_ns,
                if last_sent { OUTPUT_FLAG_LAST } else { 0 },
            );
            if lost_y {
                // The run's end is told by a LAST sample after the loop.
                last_sent = false;
            } else {
                y.t_pub_ns = clock.now_ns();
                t.publish_output(&y)?;
            }

            let mut held = true;
            let mut injected_miss = lost_y || self.plan.schedule.controller_stalled(k);
            if !self.controller_done && !lost_y {
                let due_ns = tick.deadline_ns + budget_ns;
                let (applied, lost_v) = if self.line.is_some() {
                    self.await_delayed(t, core, &plan, &y, tick.deadline_ns, due_ns)?
                } else {
                    self.await_command(t, core, &ticker, &plan, &y, tick.deadline_ns, due_ns)?
                };
                held = !applied;
                injected_miss |= lost_v;
            } else if self.controller_done {
                self.v.fill(0.0);
            }
            let late = held && !injected_miss;
            if late {
                core.late_commands += 1;
            }
            let was_safe = self.in_safe_state();
            let flags = if late { FLAG_LATE } else { 0 };
            if let Some(a) = self.finish_and_watch(t, core, k, held, flags)? {
                return Ok(LoopEnd::Aborted(a));
            }
            if was_safe && !self.in_safe_state() {
                // A valid command ended the safe state: a restarted controller's hello came
                // before it, maybe since the last look in the safe state.
                self.note_hellos(t, k)?;
            }
            core.poll_peer(|| t.poll_peer_state())?;
            self.while_safe(t, k)?;
            self.once_a_second(t, core, k)?;
            // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
            t.idle()?;
        }
        if !last_sent {
            // The ticker skipped past the last tick (or its sample was lost or stalled): still
            // tell the controller the run is over.
            let k = ticker.next_index().min(ticks);
            self.publish_last(t, k, ticker.deadline_ns(k), 0)?;
        }
        Ok(if stop.requested() && (core.rows.len() as u64) < ticks {
            LoopEnd::Stopped
        } else {
            LoopEnd::Finished
        })
    }

    #[inline]
    fn apply(&mut self, cmd: &Command) {
        self.v[..self.n].copy_from_slice(&cmd.v[..self.n]);
        self.controller_done = cmd.flags & COMMAND_FLAG_LAST != 0;
    }

    /// The lockstep loop (see the module docs).
    pub fn run_lockstep<T: PlantTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<SafeTrip>,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        let plan = WaitPlan::new(WaitStrategy::Blocking, std::time::Duration::ZERO);
        let slice_ns = 100_000_000;
        core.start_ns = clock.now_ns();
        core.first_ns = core.start_ns;
        let mut last_published = false;
        let (mut ran, mut stopped) = (0, false);
        let apply_next = self.plan.loop_cfg.late_policy == LatePolicy::ApplyNext;
        let deadline_s = self.plan.loop_cfg.command_deadline * self.plan.period_s();
        for k in 0..self.plan.ticks {
            let stopping = stop.requested();
            let last = stopping || k + 1 == self.plan.ticks;
            let deadline_ns = core.start_ns + k * self.plan.period_ns;
            self.read_plant();
            let flags = OUTPUT_FLAG_LOCKSTEP | if last { OUTPUT_FLAG_LAST } else { 0 };
            // `--inject` in virtual time: a stalled plant or a lost sample publishes nothing,
            // and a stalled controller answers nothing; neither is waited for.
            let silent = self.inject_silent(k);
            let answered = !silent && !self.plan.schedule.controller_stalled(k);
            let mut injected_miss = !answered;
            let mut y = self.output(k, deadline_ns, flags);
            if silent {
                last_published = false;
            } else {
                y.t_pub_ns = clock.now_ns();
                t.publish_output(&y)?;
                last_published = last;
            }
            let mut held = self.controller_done || !answered;
            if self.controller_done {
                self.v.fill(0.0);
            }
            while answered && !self.controller_done {
                let now = clock.now_ns();
                let r = t.wait_command(&clock, &plan, now, now + slice_ns)?;
                match r.value {
                    // Lockstep has no deadlines to be late for: a late answer is only counted.
                    Some(cmd) => {
                        if self.accept(core, &cmd, k) == Verdict::Apply {
                            if apply_next {
                                // Queued; the pick below decides, as virtual time does.
                                self.inject_queue(k, &cmd);
                                break;
                            }
                            if self.inject_lost(k) {
                                injected_miss = true;
                                held = true;
                                break;
                            }
                            record_v_oneway(core, t.peer_clock(), deadline_ns, r.at_ns, &cmd);
                            core.record(CONTROL_DELAY, deadline_ns, r.at_ns - y.t_pub_ns);
                            self.apply(&cmd);
                            held = false;
                            break;
                        }
                    }
                    None => {
                        if stop.requested() {
                            return Ok(LoopEnd::Stopped);
                        }
                        if !t.peer_present()? {
                            return Ok(LoopEnd::Aborted(Aborted::new(
                                AbortReason::ControllerGone(format!(
                                    "the controller left the loop while tick {k} waited for its command"
                                )),
                                self.t(k),
                            )));
                        }
                    }
                }
            }
            if apply_next && !self.controller_done {
                // `apply-next`: the newest command arrived by this tick's deadline, if any
                // (`LateQueue`'s rule, the same as virtual time's); a stalled plant reads none.
                let pick = if self.plan.schedule.plant_stalled(k) {
                    None
                } else {
                    self.late
                        .pick(&self.plan.schedule, k, deadline_s, &mut self.v)
                };
                held = pick.is_none();
                self.applied_late += u64::from(pick.is_some_and(|i| i != k));
                injected_miss = held;
            }
            let late = held && !injected_miss;
            if late {
                core.late_commands += 1;
            }
            // The watchdog is armed only with faults injected (K in the descriptor).
            let flags = if late { FLAG_LATE } else { 0 };
            if let Some(a) = self.finish_and_watch(t, core, k, held, flags)? {
                return Ok(LoopEnd::Aborted(a));
            }
            self.once_a_second(t, core, k)?;
            // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
            t.idle()?;
            ran = k + 1;
            if stopping {
                stopped = true;
                break;
            }
        }
        if !last_published {
            // The tick that should have carried LAST published nothing (an injected stall or
            // loss): the sample after the last tick run says the run is over.
            self.publish_last(
                t,
                ran,
                core.start_ns + ran * self.plan.period_ns,
                OUTPUT_FLAG_LOCKSTEP,
            )?;
        }
        Ok(if stopped {
            LoopEnd::Stopped
        } else {
            LoopEnd::Finished
        })
    }

    fn trip_text(&self, tr: &SafeTrip) -> String {
        let since = match tr.last_valid {
            Some(j) => format!("since tick {j}"),
            None => "since the start".to_string(),
        };
        let end = match tr.recovered {
            Some(r) => format!("recovered at tick {r} (t = {:.3} s)", self.t(r)),
            None => "not recovered by the end of the run".to_string(),
        };
        let peer = crate::loop_core::peer_text("controller", tr);
        format!(
            "tick {} (t = {:.3} s): no valid command {since}; safe command {} after {} ticks; {peer}; {end}",
            tr.tick,
            self.t(tr.tick),
            self.safe_label(),
            tr.ticks_to_safe,
        )
    }
}

/// Records `v_oneway` (the receive instant minus the command's publish stamp) on a shared clock
/// only: across two hosts (zenoh) the difference of two clocks' stamps is no latency.
fn record_v_oneway(
    core: &mut LoopCore<SafeTrip>,
    clock: PeerClock,
    deadline_ns: u64,
    at_ns: u64,
    cmd: &Command,
) {
    if clock.shared() {
        core.record(V_ONEWAY, deadline_ns, at_ns.saturating_sub(cmd.t_pub_ns));
    }
}

impl<M: PlantModel> Role for PlantRole<M> {
    const DAEMON: &'static str = "plant-daemon";
    const ROLE: &'static str = "plant";
    const PEER: &'static str = "controller";
    const CORE_FIELD: &'static str = "loop.plant_core";
    const PHASES: &'static [&'static str] = &PLANT_PHASES;
    const REJECT_REASONS: &'static [&'static str] = &REJECT_REASONS;
    type Link = AnyPlant;
    type Trip = SafeTrip;
    type Fields = PlantFields;
    type Entry = PlantTrip;

    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn core(&self) -> usize {
        self.plan.loop_cfg.plant_core
    }

    fn csv_header(&self) -> (Vec<String>, &'static [&'static str]) {
        let n = self.n;
        let mut h = vec!["t".to_string()];
        h.extend((1..=n).map(|i| format!("y{i}")));
        h.extend(self.state_names.iter().cloned());
        h.extend((1..=n).map(|i| format!("v{i}")));
        h.extend((1..=n).map(|i| format!("u{i}")));
        (h, &PLANT_FLAGS)
    }

    fn capacity(&self) -> usize {
        self.plan.ticks as usize
    }

    fn open(&self) -> Result<AnyPlant, TransportError> {
        // `--transport`: iceoryx2 (its options from the environment), UDP, Unix datagrams, or
        // zenoh (the config's [zenoh] table with the environment's overrides).
        fuzzloop_transport::select::open_plant_with(
            self.plan.transport,
            &self.plan.loop_cfg.name,
            self.plan.wait() == WaitStrategy::Blocking,
            &self.plan.zenoh,
        )
    }

    fn run(
        &mut self,
        link: &mut AnyPlant,
        core: &mut LoopCore<SafeTrip>,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        eprintln!(
            "plant-daemon: {} on loop `{}`, run {:#018x}, {} ticks of {} ({}), core {}; waiting for a controller (up to {})",
            self.plant.name(),
            self.plan.loop_cfg.name,
            self.run_id,
            self.plan.ticks,
            fuzzloop_rt::duration::format_duration(self.plan.period()),
            self.plan.mode(),
            self.core(),
            fuzzloop_rt::duration::format_duration(self.controller_timeout)
        );
        let d = self.descriptor;
        let loop_name = self.plan.loop_cfg.name.clone();
        match plant_side(link, &d, stop, &loop_name, self.controller_timeout)? {
            PlantEnd::TimedOut => Ok(LoopEnd::Aborted(Aborted::new(
                AbortReason::ControllerTimeout(format!(
                    "no controller answered the descriptor on loop `{loop_name}` within {} \
                     (is controller-daemon running with the same loop name and the same \
                     FUZZLOOP_IOX_PREFIX / FUZZLOOP_IOX_ROOT? --controller-timeout waits longer)",
                    fuzzloop_rt::duration::format_duration(self.controller_timeout)
                )),
                0.0,
            ))),
            PlantEnd::Refused(m) => {
                eprintln!("plant-daemon: {m}");
                Ok(refused(&m))
            }
            PlantEnd::Stopped => Ok(LoopEnd::Stopped),
            PlantEnd::Accepted(h) => {
                let lead_ns = (10 * self.plan.period_ns).max(2_000_000);
                eprintln!(
                    "plant-daemon: accepted by controller {:#018x}; tick 0 in {} ms",
                    h.controller_id,
                    lead_ns / 1_000_000
                );
                self.note_controller(h.controller_id);
                // The watchdog: K from the descriptor (0 in lockstep: off).
                self.arm_watchdog();
                if self.plan.lockstep {
                    self.run_lockstep(link, core, stop)
                } else {
                    self.run_realtime(link, core, monotonic_ns() + lead_ns, stop)
                }
            }
        }
    }

    fn poll_peer(link: &mut AnyPlant) -> Result<Option<PeerState>, TransportError> {
        link.poll_peer_state()
    }

    fn link_name(link: &AnyPlant) -> &'static str {
        link.name()
    }

    fn link_shares_clock(link: &AnyPlant) -> bool {
        link.peer_clock().shared()
    }

    fn before_close(&mut self, _link: &mut AnyPlant) {
        // A telemetry sample not yet taken is lost with its publisher: give a recorder
        // (`fuzzloop run --plant external`) a moment to drain the last ones (PROTOCOL.md §8).
        std::thread::sleep(std::time::Duration::from_millis(50));
    }

    fn run_id(&self) -> u64 {
        self.run_id
    }

    fn watchdog_fault(&self, core: &LoopCore<SafeTrip>) -> Option<Fault> {
        core.trips.fault(
            FaultKind::ControllerLost,
            core.trips.kept().map(|t| t.ticks_to_safe).max(),
            |t| (t.tick, self.t(t.tick)),
            |t| self.trip_text(t),
        )
    }

    fn watchdog_entries(&self, core: &LoopCore<SafeTrip>) -> Vec<PlantTrip> {
        core.trips
            .kept()
            .map(|tr| PlantTrip {
                tick: tr.tick,
                t_s: self.t(tr.tick),
                last_valid_tick: tr.last_valid,
                ticks_to_safe: tr.ticks_to_safe,
                peer: tr.peer.label().to_string(),
                peer_detail: tr.peer.to_string(),
                recovered_tick: tr.recovered,
            })
            .collect()
    }

    fn fields(&self, _core: &LoopCore<SafeTrip>) -> PlantFields {
        PlantFields {
            ticks_planned: self.plan.ticks,
            stale_commands: self.stale_commands,
            controller_ids: self.controller_ids.clone(),
            plant: self.plant.name().to_string(),
            late_tolerance_ns: LATE_TOLERANCE_NS,
            applied_late: self.applied_late,
            injected: self.plan.injected(&self.injected),
        }
    }

    fn rejected_what(&self) -> &'static str {
        "commands rejected and never applied"
    }

    fn final_counts(&self, core: &LoopCore<SafeTrip>) -> String {
        format!(
            "{} late commands, {} overruns, {} stale",
            core.late_commands, core.overruns, self.stale_commands
        )
    }
}

fn refused(m: &Mismatch) -> LoopEnd {
    LoopEnd::Aborted(Aborted::new(
        AbortReason::ProtocolMismatch(m.to_string()),
        0.0,
    ))
}

/// The descriptor of a plant model `name` of subsystem orders `orders`, for run `run_id`. Refuses
/// (naming `plant.model`) a plant larger than the protocol's fixed sizes.
pub fn descriptor(
    name: &str,
    orders: &[usize],
    run_id: u64,
    period_ns: u64,
    command_budget_ns: u64,
    watchdog_ticks: u32,
    lockstep: bool,
) -> Result<PlantDescriptor, ConfigError> {
    let n = orders.len();
    let n_states: usize = orders.iter().sum();
    if n > MAX_OUTPUTS.min(MAX_INPUTS) || n_states > MAX_STATES {
        return Err(ConfigError::invalid(
            "plant.model",
            format!(
                "`{name}` has {n} inputs/outputs and {n_states} states; the protocol carries at most \
                 {MAX_OUTPUTS} outputs, {MAX_INPUTS} inputs and {MAX_STATES} states"
            ),
        ));
    }
    let mut d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        flags: DESCRIPTOR_FLAG_TELEMETRY
            | if lockstep {
                DESCRIPTOR_FLAG_LOCKSTEP
            } else {
                0
            },
        run_id,
        period_ns,
        command_budget_ns,
        n_outputs: n as u32,
        n_inputs: n as u32,
        n_states: n_states as u32,
        watchdog_ticks: if lockstep { 0 } else { watchdog_ticks },
        plant_name: encode_name(name).map_err(|e| {
            ConfigError::invalid(
                "plant.model",
                format!("the name `{name}` cannot be sent: {e}"),
            )
        })?,
        ..Default::default()
    };
    for (i, &m) in orders.iter().enumerate() {
        d.state_orders[i] = m as u32;
    }
    for i in 0..n {
        // "y1".."y8" and "v1".."v8" always fit the 16-byte field.
        d.signal_names[i] = encode_name(&format!("y{}", i + 1)).unwrap_or_default();
        d.signal_names[MAX_OUTPUTS + i] = encode_name(&format!("v{}", i + 1)).unwrap_or_default();
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reports of a run of ticks, from `applied_over` chained as `finish_tick` does:
    /// each tick's (fresh, safe, held seq, v1).
    fn chain(ticks: &[(bool, bool, Option<u64>, f64)]) -> Vec<AppliedCommand> {
        let mut prev = AppliedCommand::default();
        let mut out = Vec::new();
        for (k, &(fresh, safe, held, v)) in ticks.iter().enumerate() {
            prev = applied_over(&prev, k as u64, fresh, safe, held, &[v, -v]);
            out.push(prev);
        }
        out
    }

    #[test]
    fn applied_fields_for_every_case() {
        use AppliedKind::*;
        // Tick 0 before the first command; 1, 2 fresh; 3 late; 4 skipped (overrun: held);
        // 5, 6 safe (zero); 7 fresh again; 8 held; 9 safe (a ramp's value).
        let r = chain(&[
            (false, false, Option::None, 0.0),
            (true, false, Some(1), 1.0),
            (true, false, Some(2), 2.0),
            (false, false, Some(2), 2.0),
            (false, false, Some(2), 2.0),
            (false, true, Some(2), 0.0),
            (false, true, Some(2), 0.0),
            (true, false, Some(7), 3.0),
            (false, false, Some(7), 3.0),
            (false, true, Some(7), 1.5),
        ]);
        let got: Vec<_> = r.iter().map(|a| (a.kind, a.seq, a.episode_start)).collect();
        assert_eq!(
            got,
            [
                (None, Option::None, Some(0)),
                (New, Some(1), Option::None),
                (New, Some(2), Option::None),
                (Held, Some(2), Some(3)),
                (Held, Some(2), Some(3)),
                (Safe, Option::None, Some(3)),
                (Safe, Option::None, Some(3)),
                (New, Some(7), Option::None),
                (Held, Some(7), Some(8)),
                (Safe, Option::None, Some(8)),
            ]
        );
        assert_eq!(&r[2].v[..3], &[2.0, -2.0, 0.0]);
        assert_eq!(&r[9].v[..2], &[1.5, -1.5]);
        // Sample 0 reports nothing; sample k + 1 carries the report of tick k, sentinels and all.
        let mut y = PlantOutput {
            n_outputs: 2,
            n_inputs: 2,
            ..Default::default()
        };
        y.set_applied(&AppliedCommand::default());
        assert_eq!(
            y.applied_kind,
            fuzzloop_protocol::plant_to_controller::APPLIED_NONE
        );
        assert_eq!(
            y.episode_start,
            fuzzloop_protocol::plant_to_controller::NO_TICK
        );
        y.set_applied(&r[5]);
        assert_eq!(y.check(), Ok(()));
        assert_eq!(y.applied(), Some(r[5]));
    }

    #[test]
    fn no_command_ever_is_one_episode_from_tick_0_then_safe() {
        let r = chain(&[
            (false, false, None, 0.0),
            (false, false, None, 0.0),
            (false, true, None, 0.0),
        ]);
        assert_eq!(r[1].kind, AppliedKind::None);
        assert_eq!(r[2].kind, AppliedKind::Safe);
        assert!(
            r.iter()
                .all(|a| a.episode_start == Some(0) && a.seq.is_none())
        );
    }
}
