//! The controller end of a loop: any [`ControlLaw`] (controller-daemon's Tong–Li controller)
//! plugged into the runtime as a [`Role`], driven by the plant's samples as they arrive. The law
//! gives the step, its observer and adaptation hooks and y_r; the waits, the checks of the
//! samples, the watchdog and the rows are the end's.
//!
//! Per sample:
//!
//! 1. wait for it with the configured strategy: `predict` sleeps until the plant's next publish
//!    instant (the previous sample's deadline + T) minus `loop.spin_window`, warms the caches up
//!    with one evaluation of the law (scratch only), then spins until the sample or the plant's
//!    command deadline for that tick (after which an answer is useless), then moves on to the
//!    next grid point. `spin` polls all the time; `blocking` sleeps in the transport's event
//!    wait. The first sample, whose instant is not known yet, is spun for (`blocking`: waited
//!    for). In lockstep every wait is `blocking`, with no deadline;
//! 2. drain the queue, checking every sample: `PlantOutput::check`, the count, and the echo rules
//!    (`classify_output`: run id, duplicate, old, future). A rejected sample is counted by reason
//!    and never touches the controller; of the valid ones the newest is answered, older ones are
//!    `superseded`;
//! 3. record `y_oneway` = receive − t_pub_ns; copy x̂ (before the step) into the row; keep what
//!    the plant applied over the tick before the sample ([`ControllerRole::applied`], protocol
//!    v2) beside the plant's safe rule ([`ControllerRole::safe_rule`]);
//! 4. `ControlLaw::answer(k, t_k = sample.t_plant_s, y, gap, v)`, timed as `compute`: one step
//!    when the previous answer was for k − 1; after a gap (ticks this controller never
//!    answered: a stall of either side, lost samples) the law's gap rule first integrates the
//!    gap ticks with the y of the samples drained and not answered (else interpolated) and the
//!    command the plant applied over each, rebuilt from the sample's `applied_*` fields, K and
//!    the safe rule (`GapView`; issue 20, `fuzzloop_law::gap`). Counted in controller.json's
//!    `gaps`;
//! 5. publish `Command{run_id, seq (echo), t_recv_ns, t_pub_ns, compute_ns, v}`;
//! 6. store the row (with y_r(t_k), computed after the publish), check the state against
//!    `run.bound`, and stop after the plant's LAST sample.
//!
//! **The watchdog** (real time only): when no valid sample came for K periods
//! (`loop.watchdog_ticks`), the controller freezes its adaptation (θ, ε̂ stop changing; commands
//! carry `COMMAND_FLAG_FROZEN`), asks the transport whether the plant is dead or only slow,
//! reports `plant_lost`, and waits:
//! - samples of the same run come back: they are answered at once, through the gap rule, and
//!   the adaptation resumes at once (a law without a gap rule: after K of them);
//! - a new plant (a descriptor with another `run_id`) announces itself: it is checked as at the
//!   handshake and answered; the observer is reset (x̂ ← x̂(0)), θ and ε̂ are kept, and the
//!   adaptation resumes K samples after its first;
//! - the plant's output publisher is gone (it left cleanly, without a LAST sample): `plant_gone`,
//!   from iceoryx2's answer at the trip, or from the publisher missing for K periods (a plant
//!   that stalled first, or one that left before its first sample; see `plant_left`);
//! - nothing comes for `--plant-timeout`: `plant_gone`.
//!
//! Without the watchdog (lockstep) the plant is taken for gone when its output publisher
//! disappears, or when no sample came for `--plant-timeout`. Nothing here allocates, locks or
//! prints per sample; a watchdog trip (a fault) prints a line.

use std::time::Duration;

use crate::files::{ControllerFields, ControllerLoss, GapCounts, Injected, Mode};
use crate::handshake::{ControllerEnd, controller_side};
use crate::loop_core::bound_abort;
use crate::model::{ControlLaw, GapDone, GapTicks};
use crate::{LoopCore, LoopEnd, Plan, Role, Trip};
use fuzzloop_faults::inject::{LateQueue, Schedule};
use fuzzloop_faults::{AbortReason, Aborted, Fault, FaultKind};
use fuzzloop_protocol::controller_to_plant::{COMMAND_FLAG_FROZEN, COMMAND_FLAG_LAST};
use fuzzloop_protocol::handshake::{self, Expected, check_descriptor};
use fuzzloop_protocol::plant_to_controller::{DESCRIPTOR_FLAG_LOCKSTEP, OUTPUT_FLAG_LAST};
use fuzzloop_protocol::sequence::{LastOutput, OutputMatch, classify_output};
use fuzzloop_protocol::{
    AppliedCommand, AppliedKind, Command, ControllerHello, MAX_INPUTS, MAX_OUTPUTS,
    PlantDescriptor, PlantOutput, SafeRule,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock, monotonic_ns};
use fuzzloop_rt::config::{ConfigError, LatePolicy, WaitStrategy};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::select::AnyController;
use fuzzloop_transport::{
    ControllerTransport, PeerClock, PeerState, Received, TransportError, WaitPlan,
};

/// The latency phases the controller records, in this order.
pub const CONTROLLER_PHASES: [&str; 2] = ["y_oneway", "compute"];
const Y_ONEWAY: usize = 0;
const COMPUTE: usize = 1;

/// Reasons a sample is rejected, as `controller.json`'s `rejected` names them: the four of
/// [`fuzzloop_faults::CHECK_REASONS`], then `n_outputs` not the controller's (`wrong_count`),
/// another run's id (`foreign_run`), the last sequence number again (`duplicate`), an older one
/// (`old`), timestamps that cannot be real (`future`). `wrong_count` covers `n_inputs` too.
pub const REJECT_REASONS: [&str; 9] =
    fuzzloop_faults::reject_reasons!["wrong_count", "foreign_run", "duplicate", "old", "future",];
const WRONG_COUNT: usize = 4;
const FOREIGN_RUN: usize = 5;
const DUPLICATE: usize = 6;
const OLD: usize = 7;
const FUTURE: usize = 8;

/// How many plant runs controller.json keeps.
const RUNS_KEPT: usize = 8;

/// The most plant-output samples the controller reads in one wake-up: twice the subscriber's
/// queue (PROTOCOL.md §2), so a full queue is always drained, and a flood that refills it as it
/// is read costs a bounded time per tick (issue 14).
pub const OUTPUT_DRAIN_MAX: usize =
    2 * fuzzloop_protocol::services::PLANT_OUTPUT.subscriber_max_buffer_size;

/// The time a catch-up may take before its answer: two periods, at least 2 ms. Past it, the gap
/// is treated as one past `loop.max_catchup` (not integrated), so that a slow law (substeps at
/// their caps) still answers, and answers SIGTERM, promptly.
const CATCHUP_BUDGET_PERIODS: u64 = 2;
const CATCHUP_BUDGET_MIN_NS: u64 = 2_000_000;
/// A gap tick's cost over an ordinary step's, taken from above (RK4's four evaluations against
/// the step's one or two, with the observer fed the applied command).
const CATCHUP_COST_FACTOR: u64 = 4;

/// Commands this controller sent that the gap rule can look up (the held command of an
/// episode is the one sent for `episode_start − 1`).
const SENT_KEPT: usize = 16;

/// Drained samples the gap rule keeps: as many as the plant-output queue holds besides the
/// answered one (PROTOCOL.md §2), the newest. So a controller that was away for a while knows
/// the y of the same ticks whether it read them one by one or all at once on its return, and
/// `sim --inject`'s virtual queue holds the same.
const DRAINED_KEPT: usize =
    fuzzloop_protocol::services::PLANT_OUTPUT.subscriber_max_buffer_size - 1;

/// What the gap rule knows of the ticks the controller never answered (issue 20): the newest
/// valid samples read since the last answer and not answered (their y), and the last commands
/// it sent (what the plant held). Fixed-size: nothing allocates per sample.
#[derive(Debug, Clone)]
struct GapMemory {
    drained_seq: [u64; DRAINED_KEPT],
    drained_y: [[f64; MAX_OUTPUTS]; DRAINED_KEPT],
    drained: usize,
    drained_next: usize,
    sent_seq: [u64; SENT_KEPT],
    sent_v: [[f64; MAX_INPUTS]; SENT_KEPT],
    sent_len: usize,
    sent_next: usize,
}

impl Default for GapMemory {
    fn default() -> Self {
        GapMemory {
            drained_seq: [0; DRAINED_KEPT],
            drained_y: [[0.0; MAX_OUTPUTS]; DRAINED_KEPT],
            drained: 0,
            drained_next: 0,
            sent_seq: [0; SENT_KEPT],
            sent_v: [[0.0; MAX_INPUTS]; SENT_KEPT],
            sent_len: 0,
            sent_next: 0,
        }
    }
}

impl GapMemory {
    /// A drained sample of tick `seq` with outputs `y`, not answered; the oldest kept one goes
    /// when full.
    fn keep(&mut self, seq: u64, y: &[f64]) {
        let i = self.drained_next;
        self.drained_seq[i] = seq;
        self.drained_y[i][..y.len()].copy_from_slice(y);
        self.drained_next = (i + 1) % DRAINED_KEPT;
        self.drained = (self.drained + 1).min(DRAINED_KEPT);
    }

    /// Forgets the drained samples (after an answer).
    fn clear_drained(&mut self) {
        self.drained = 0;
        self.drained_next = 0;
    }

    /// The command `v` sent for sample `seq`.
    fn sent(&mut self, seq: u64, v: &[f64]) {
        self.sent_seq[self.sent_next] = seq;
        self.sent_v[self.sent_next][..v.len()].copy_from_slice(v);
        self.sent_next = (self.sent_next + 1) % SENT_KEPT;
        self.sent_len = (self.sent_len + 1).min(SENT_KEPT);
    }

    /// The command sent for sample `seq`, if still kept; else the last one sent (zero before
    /// any).
    fn command_for(&self, seq: Option<u64>) -> &[f64; MAX_INPUTS] {
        const ZERO: [f64; MAX_INPUTS] = [0.0; MAX_INPUTS];
        if self.sent_len == 0 {
            return &ZERO;
        }
        let newest = (self.sent_next + SENT_KEPT - 1) % SENT_KEPT;
        seq.and_then(|s| {
            (0..self.sent_len)
                .map(|i| (newest + SENT_KEPT - i) % SENT_KEPT)
                .find(|&i| self.sent_seq[i] == s)
        })
        .map_or(&self.sent_v[newest], |i| &self.sent_v[i])
    }
}

/// Lockstep under `loop.late_policy = "apply-next"`: the plant's choice of command replayed from
/// the schedule and the commands this controller sent ([`LateQueue`], the rule plant-daemon and
/// virtual time apply), so that the gap rule knows what the plant applied over a tick this
/// controller did not answer even when that was a late command, as virtual time knows it. A
/// tick is replayed once every command that could apply at it has been sent: the gap ticks at
/// the next answer, an answered tick after its command. Allocated in [`LateMirror::new`].
#[derive(Debug, Clone)]
struct LateMirror {
    queue: LateQueue,
    deadline_s: f64,
    /// The next tick to replay.
    next: u64,
    /// What the plant applies (the last command it picked).
    current: [f64; MAX_INPUTS],
    /// Ring of what it applied per tick: (tick, v).
    ticks: Vec<u64>,
    v: Vec<[f64; MAX_INPUTS]>,
    n: usize,
}

impl LateMirror {
    fn new(n: usize, sched: &Schedule, deadline_s: f64, kept: usize) -> Self {
        LateMirror {
            queue: LateQueue::new(n, sched),
            deadline_s,
            next: 0,
            current: [0.0; MAX_INPUTS],
            ticks: vec![u64::MAX; kept.max(2)],
            v: vec![[0.0; MAX_INPUTS]; kept.max(2)],
            n,
        }
    }

    /// Replays the plant's ticks up to `end` (exclusive): a stalled plant reads nothing; else
    /// it applies its pick, or holds.
    fn replay_to(&mut self, sched: &Schedule, end: u64) {
        let mut pick = [0.0; MAX_INPUTS];
        while self.next < end {
            let j = self.next;
            if !sched.plant_stalled(j)
                && self
                    .queue
                    .pick(sched, j, self.deadline_s, &mut pick[..self.n])
                    .is_some()
            {
                self.current = pick;
            }
            let slot = (j % self.ticks.len() as u64) as usize;
            self.ticks[slot] = j;
            self.v[slot] = self.current;
            self.next += 1;
        }
    }

    /// The command answering sample k was sent: delivered unless `drop-v` loses it.
    fn sent(&mut self, sched: &Schedule, k: u64, v: &[f64]) {
        if !sched.drop_v(k) {
            self.queue.push(k, v);
        }
    }

    /// What the plant applied over `tick`, if replayed and still kept.
    fn applied(&self, tick: u64) -> Option<&[f64]> {
        let slot = (tick % self.ticks.len() as u64) as usize;
        (self.ticks[slot] == tick).then(|| &self.v[slot][..self.n])
    }
}

/// The gap of one answer as the law's gap rule reads it ([`GapTicks`]): the drained samples,
/// and what the answered sample says the plant applied over the tick before it, extended over
/// the gap by PROTOCOL.md §7: the ticks of its episode before the K-th held the command of
/// `episode_start − 1`, the K-th on were safe (`safe_rule`, j = tick − s + 1 from
/// s = `episode_start` + K − 1). A gap tick outside any episode the sample names (it cannot
/// be fresh: this controller did not answer it) held the last command sent.
struct GapView<'a> {
    memory: &'a GapMemory,
    /// Lockstep under `apply-next`: what the plant applied per tick, replayed.
    mirror: Option<&'a LateMirror>,
    applied: &'a AppliedCommand,
    /// The plant's K (its descriptor's; 0: no safe state).
    watchdog_ticks: u64,
    safe_rule: SafeRule,
    /// The gap ticks the catch-up budget affords.
    catchup_limit: u64,
    n: usize,
}

impl GapTicks for GapView<'_> {
    fn catchup_limit(&self) -> u64 {
        self.catchup_limit
    }

    fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool {
        let m = self.memory;
        match (0..m.drained).find(|&i| m.drained_seq[i] == tick) {
            Some(i) => {
                y.copy_from_slice(&m.drained_y[i][..self.n]);
                true
            }
            None => false,
        }
    }

    fn applied(&self, tick: u64, v: &mut [f64]) -> bool {
        let a = self.applied;
        let episode = match a.kind {
            AppliedKind::Held | AppliedKind::Safe => a.episode_start,
            AppliedKind::New | AppliedKind::None => None,
        };
        let held: &[f64] = if a.kind == AppliedKind::Held {
            &a.v[..self.n]
        } else {
            &self
                .memory
                .command_for(episode.and_then(|e| e.checked_sub(1)))[..self.n]
        };
        match episode {
            Some(e) if self.watchdog_ticks > 0 && tick >= e + self.watchdog_ticks - 1 => {
                let s = e + self.watchdog_ticks - 1;
                self.safe_rule.command(tick - s + 1, held, v);
                true
            }
            _ => {
                match self.mirror.and_then(|m| m.applied(tick)) {
                    Some(x) => v.copy_from_slice(x),
                    None => v.copy_from_slice(held),
                }
                false
            }
        }
    }
}

/// One trip of the controller's watchdog (`plant_lost`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loss {
    /// The tick it tripped at: the last sample's seq + K.
    pub tick: u64,
    /// Its plant time.
    pub t_s: f64,
    /// The last valid sample's seq.
    pub last_seq: u64,
    /// What the transport said about the plant.
    pub peer: PeerState,
    /// The seq of the first sample answered again.
    pub resumed_seq: Option<u64>,
    /// The run id of a new plant picked up meanwhile.
    pub picked_up: Option<u64>,
    /// Samples that arrived after the last valid one and were rejected, up to the trip.
    pub rejected: u64,
}

impl Trip for Loss {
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

/// How long one wait for a sample lasts before the loop looks around (stop, descriptor, peer)
/// when no sample is expected on a grid (lockstep, or before the first sample).
const WAIT_SLICE_NS: u64 = 100_000_000;

/// The plant being served and where the loop stands with it (a new plant replaces it after a
/// loss).
struct Serving {
    /// Its descriptor.
    d: PlantDescriptor,
    /// Our hello to it, sent again while it re-publishes its descriptor.
    hello: ControllerHello,
    /// Its last sample answered (or stalled over).
    last: Option<LastOutput>,
    /// When its next sample is due.
    expected_ns: u64,
    /// When a sample of it was last received.
    last_recv_ns: u64,
}

/// The waits of the loop: the configured one, and the first one (before any sample: spin, or
/// blocking where the loop blocks). Lockstep always blocks.
struct Waits {
    lockstep: bool,
    strategy: WaitStrategy,
    plan: WaitPlan,
    first: WaitPlan,
}

impl Waits {
    fn new(lockstep: bool, cfg: &fuzzloop_rt::config::LoopConfig) -> Self {
        let strategy = if lockstep {
            WaitStrategy::Blocking
        } else {
            cfg.wait
        };
        let first = if strategy == WaitStrategy::Blocking {
            WaitStrategy::Blocking
        } else {
            WaitStrategy::Spin
        };
        Waits {
            lockstep,
            strategy,
            plan: WaitPlan::new(strategy, cfg.spin_window),
            first: WaitPlan::new(first, Duration::ZERO),
        }
    }
}

/// The controller role: the controller and its loop's own state.
pub struct ControllerRole<L: ControlLaw> {
    plan: Plan,
    /// The controller.
    pub controller: L,
    state_names: Vec<String>,
    /// What the config expects of a plant.
    pub expected: Expected,
    /// This controller's random id (sent in its hello).
    pub controller_id: u64,
    /// `--plant-timeout`.
    pub plant_timeout: Duration,
    /// Samples dropped because a newer one was queued.
    pub superseded: u64,
    run_ids: Vec<u64>,
    /// The run id of the descriptor the handshake answered (accepted or refused).
    handshake_run_id: u64,
    plant_name: Option<String>,
    mode: Mode,
    /// K; 0 = off.
    watchdog_ticks: u64,
    /// The watchdog tripped and no valid sample came since.
    lost: bool,
    /// Samples still to answer, after the plant came back, before the adaptation resumes.
    resume_left: u64,
    /// The plant left cleanly: the answer about a lost plant was `gone`, or its output
    /// publisher is no longer there.
    peer_left: bool,
    /// The last answer about a lost plant was `dead`: its publisher may be cleaned up, and its
    /// successor is waited for.
    peer_dead: bool,
    /// Since when the plant's output publisher has been missing (see [`Self::plant_left`]).
    absent_since_ns: Option<u64>,
    /// The served plant's safe rule, from its descriptor.
    safe_rule: SafeRule,
    /// What the plant applied over the tick before the last answered sample.
    applied: AppliedCommand,
    /// What the gap rule knows of the ticks this controller did not answer.
    gap_memory: GapMemory,
    /// Lockstep under `apply-next`: the plant's picks replayed.
    late_mirror: Option<LateMirror>,
    /// What the gap rule did.
    gaps: GapCounts,
    /// What `--inject` did here.
    injected: Injected,
    /// Samples of an injected stall are kept for the gap rule until the next answer.
    stall_carry: bool,
    /// A new plant was picked up and has not answered yet (its first K answers stay frozen).
    new_plant: bool,
    /// The last answer's compute time per tick it integrated, ns (0 before the first).
    tick_cost_ns: u64,
    n: usize,
    yr: [f64; MAX_OUTPUTS],
    v: [f64; MAX_INPUTS],
    xhat: Vec<f64>,
    last_t_s: f64,
    last_y: [f64; MAX_OUTPUTS],
    warm_v: [f64; MAX_INPUTS],
    warm_g: [f64; MAX_INPUTS],
}

impl<L: ControlLaw> ControllerRole<L> {
    /// The role for `controller` as `plan` says. Refuses (naming `controller.subsystem`) more
    /// subsystems than the protocol carries.
    pub fn new(
        plan: Plan,
        controller: L,
        state_names: Vec<String>,
        plant_timeout: Duration,
    ) -> Result<Self, ConfigError> {
        let n = controller.orders().len();
        if n > MAX_OUTPUTS.min(MAX_INPUTS) {
            return Err(ConfigError::invalid(
                "controller.subsystem",
                format!(
                    "{n} subsystems; the protocol carries at most {MAX_OUTPUTS} outputs and {MAX_INPUTS} inputs"
                ),
            ));
        }
        let late_mirror = (plan.lockstep && plan.loop_cfg.late_policy == LatePolicy::ApplyNext)
            .then(|| {
                LateMirror::new(
                    n,
                    &plan.schedule,
                    plan.loop_cfg.command_deadline * plan.period_s(),
                    (plan.loop_cfg.max_catchup.as_nanos() / u128::from(plan.period_ns.max(1)))
                        as usize
                        + 2,
                )
            });
        Ok(ControllerRole {
            expected: Expected::new(n as u32, n as u32, plan.period_ns),
            controller_id: fuzzloop_rt::process::random_u64(),
            xhat: vec![0.0; controller.xhat().len()],
            mode: plan.mode(),
            plan,
            controller,
            state_names,
            plant_timeout,
            superseded: 0,
            run_ids: Vec::with_capacity(RUNS_KEPT),
            handshake_run_id: 0,
            plant_name: None,
            watchdog_ticks: 0,
            lost: false,
            resume_left: 0,
            peer_left: false,
            peer_dead: false,
            absent_since_ns: None,
            safe_rule: SafeRule::Zero,
            applied: AppliedCommand::default(),
            late_mirror,
            gap_memory: GapMemory::default(),
            gaps: GapCounts::default(),
            injected: Injected::default(),
            stall_carry: false,
            new_plant: false,
            tick_cost_ns: 0,
            n,
            yr: [0.0; MAX_OUTPUTS],
            v: [0.0; MAX_INPUTS],
            last_t_s: 0.0,
            last_y: [0.0; MAX_OUTPUTS],
            warm_v: [0.0; MAX_INPUTS],
            warm_g: [0.0; MAX_INPUTS],
        })
    }

    /// Arms the watchdog (real time only; lockstep ignores it): K = `loop.watchdog_ticks`.
    pub fn arm_watchdog(&mut self) {
        self.watchdog_ticks = u64::from(self.plan.loop_cfg.watchdog_ticks);
    }

    /// The plant runs accepted, in order.
    pub fn run_ids(&self) -> &[u64] {
        &self.run_ids
    }

    /// What the plant applied over [t_{k-1}, t_k], k the last answered sample: its command v,
    /// that command's seq, new, held, safe or none, and where a held-or-safe episode began
    /// (PROTOCOL.md §7). The default (nothing applied) before the first sample.
    pub fn applied(&self) -> &AppliedCommand {
        &self.applied
    }

    /// The served plant's safe command, from its descriptor: with K, what it applied on the ticks
    /// of a gap no sample describes.
    pub fn safe_rule(&self) -> SafeRule {
        self.safe_rule
    }

    /// Takes the safe rule of the plant of `d` (accepted, so its rule is valid).
    fn serve(&mut self, d: &PlantDescriptor) {
        self.safe_rule = d.safe_rule().unwrap_or(SafeRule::Zero);
        self.applied = AppliedCommand::default();
        // Its ticks are not the old plant's: no gap between the two.
        self.gap_memory = GapMemory::default();
        self.controller.forget_answers();
    }

    /// What the gap rule did so far.
    pub fn gaps(&self) -> &GapCounts {
        &self.gaps
    }

    fn note_run(&mut self, run_id: u64) {
        if self.run_ids.len() < RUNS_KEPT && !self.run_ids.contains(&run_id) {
            self.run_ids.push(run_id);
        }
    }

    /// The watchdog trips: freeze the adaptation, say so, and ask whether the plant is dead or
    /// only slow. Once per trip.
    fn trip<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        last: LastOutput,
    ) {
        self.lost = true;
        self.resume_left = 0;
        self.controller.set_adaptation_frozen(true);
        let k = self.watchdog_ticks;
        let loss = Loss {
            tick: last.seq + k,
            t_s: self.last_t_s + k as f64 * self.plan.period_s(),
            last_seq: last.seq,
            peer: PeerState::Unknown,
            resumed_seq: None,
            picked_up: None,
            rejected: 0,
        };
        core.trip(
            loss,
            format_args!(
                "plant_lost at tick {} (t = {:.3} s): no sample for {k} periods; adaptation frozen; waiting for the plant or a new one",
                loss.tick, loss.t_s
            ),
            || t.ask_peer_state(),
        );
    }

    /// The transport's answer about a lost plant, if it came. Never blocks.
    fn poll_peer<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
    ) -> Result<(), TransportError> {
        if let Some(a) = core.poll_peer(|| t.poll_peer_state())? {
            self.peer_left = a.peer == PeerState::Gone;
            self.peer_dead = matches!(a.peer, PeerState::Dead { .. });
        }
        Ok(())
    }

    /// Whether the plant left cleanly while nothing comes from it: iceoryx2 answered `gone` at the
    /// trip, or, with no question pending and no `dead` answer, its output publisher has been
    /// missing for `settle_ns` (K periods). That covers a plant that left after the trip's answer
    /// (`alive`: it stalled first, then exited) and one that left before its first sample. A dead
    /// plant's publisher, cleaned up by the answer or by a successor's start, does not count: the
    /// successor is waited for, and creates its publisher within `settle_ns` of its node.
    fn plant_left<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &LoopCore<Loss>,
        waiting: bool,
        now_ns: u64,
        settle_ns: u64,
    ) -> Result<bool, TransportError> {
        if !waiting || self.peer_left {
            return Ok(self.peer_left);
        }
        if self.peer_dead || core.peer_pending() || t.peer_present()? {
            self.absent_since_ns = None;
            return Ok(false);
        }
        let since = *self.absent_since_ns.get_or_insert(now_ns);
        self.peer_left = now_ns.saturating_sub(since) >= settle_ns;
        Ok(self.peer_left)
    }

    /// A new plant's descriptor while the plant is lost: check it as the handshake does and
    /// answer. Accepted: the observer is reset, and the hello to keep re-sending is returned.
    fn take_new_plant<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        nd: &PlantDescriptor,
        lockstep: bool,
    ) -> Result<Option<ControllerHello>, TransportError> {
        if (nd.flags & DESCRIPTOR_FLAG_LOCKSTEP != 0) != lockstep {
            return Ok(None);
        }
        let result = check_descriptor(nd, &self.expected);
        let hello = handshake::hello(nd, &self.expected, self.controller_id, &result);
        t.publish_hello(&hello)?;
        if let Err(m) = result {
            eprintln!("controller-daemon: refused a new plant: {m}");
            return Ok(None);
        }
        self.controller.reset_observer();
        self.new_plant = true;
        self.peer_left = false;
        self.peer_dead = false;
        self.absent_since_ns = None;
        self.note_run(nd.run_id);
        if let Some(l) = core.trips.latest_mut() {
            l.picked_up = Some(nd.run_id);
        }
        eprintln!(
            "controller-daemon: picked up plant `{}`, run {:#018x}; observer reset, adaptation frozen until {} samples",
            nd.name().unwrap_or("?"),
            nd.run_id,
            self.watchdog_ticks
        );
        Ok(Some(hello))
    }

    /// The first valid sample after a trip. With the law's gap rule, the same plant's answer
    /// catches up on the gap and the adaptation resumes at once (the rule freezes it over the
    /// plant's safe ticks, and for K answers after a gap past `loop.max_catchup`); a new plant,
    /// or a law without the rule, resumes after K samples.
    fn resume(&mut self, core: &mut LoopCore<Loss>, seq: u64, run_id: u64) {
        self.lost = false;
        self.peer_left = false;
        self.peer_dead = false;
        self.absent_since_ns = None;
        if let Some(l) = core.trips.latest_mut() {
            l.resumed_seq = Some(seq);
        }
        if self.controller.has_gap_rule() && !self.new_plant {
            self.resume_left = 0;
            self.controller.set_adaptation_frozen(false);
            eprintln!(
                "controller-daemon: plant run {run_id:#018x} answered again at seq {seq}; the gap rule catches up on the ticks in between (loop.max_catchup, loop.reentry)"
            );
        } else {
            self.resume_left = self.watchdog_ticks;
            eprintln!(
                "controller-daemon: plant run {run_id:#018x} answered again at seq {seq}; adaptation resumes after {} samples",
                self.watchdog_ticks
            );
        }
        self.new_plant = false;
    }

    /// The "plant is gone" rule without the watchdog: its output publisher left, or no sample
    /// came for `timeout_ns` since `since_ns`.
    fn plant_silent<T: ControllerTransport>(
        t: &mut T,
        now_ns: u64,
        since_ns: u64,
        timeout_ns: u64,
    ) -> Result<Option<AbortReason>, TransportError> {
        if !t.peer_present()? {
            return Ok(Some(AbortReason::PlantGone(
                "the plant's output publisher left the loop without a LAST sample".into(),
            )));
        }
        if now_ns.saturating_sub(since_ns) >= timeout_ns {
            return Ok(Some(AbortReason::PlantGone(format!(
                "no sample for {} s (--plant-timeout)",
                (now_ns - since_ns) as f64 * 1e-9
            ))));
        }
        Ok(None)
    }

    /// `Ok`: the next sample, for the controller; `Err(reason)`: rejected. Counts skipped
    /// sequence numbers as overruns.
    #[inline]
    fn classify(
        &self,
        core: &mut LoopCore<Loss>,
        y: &PlantOutput,
        d: &PlantDescriptor,
        last: Option<LastOutput>,
        now_ns: u64,
    ) -> Result<(), usize> {
        if let Err(e) = y.check() {
            return Err(fuzzloop_faults::check_reason(&e));
        }
        if y.n_outputs as usize != self.n || y.n_inputs as usize != self.n {
            return Err(WRONG_COUNT);
        }
        match classify_output(y, d.run_id, d.period_ns, last, now_ns) {
            OutputMatch::Next { skipped } => {
                core.overruns += skipped.saturating_sub(self.injected_between(last, y.seq));
                Ok(())
            }
            OutputMatch::Duplicate => Err(DUPLICATE),
            OutputMatch::Old => Err(OLD),
            OutputMatch::ForeignRun => Err(FOREIGN_RUN),
            OutputMatch::Future => Err(FUTURE),
        }
    }

    /// Of the ticks after `last` and before `seq` (the samples that never came), those an
    /// injected fault accounts for (a plant stall, a lost sample, this controller's own stall,
    /// `--inject`): not overruns.
    fn injected_between(&self, last: Option<LastOutput>, seq: u64) -> u64 {
        let s = &self.plan.schedule;
        let Some(l) = last else { return 0 };
        if s.is_empty() {
            return 0;
        }
        (l.seq + 1..seq)
            .filter(|&j| s.plant_stalled(j) || s.drop_y(j) || s.controller_stalled(j))
            .count() as u64
    }

    /// The `predict` wait with a cache warm-up: take a sample that is already queued; else sleep
    /// until `expected − spin_window`, evaluate the law once at the current state
    /// ([`ControlLaw::warm_up`]: scratch only) so that the step's code and data are in cache
    /// again after the sleep (a vCPU that slept for most of a millisecond comes back with cold
    /// caches: the first step costs 3–4× a warm one), then spin until the sample or `due_ns`.
    fn predict<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        clock: &MonotonicClock,
        expected_ns: u64,
        due_ns: u64,
    ) -> Result<Received<PlantOutput>, TransportError> {
        if let Some(y) = t.receive_output()? {
            return Ok(Received {
                value: Some(y),
                at_ns: clock.now_ns(),
            });
        }
        let spin_window_ns = fuzzloop_rt::clock::duration_ns(self.plan.loop_cfg.spin_window);
        let wake_ns = expected_ns.saturating_sub(spin_window_ns).min(due_ns);
        if wake_ns > clock.now_ns() {
            clock.sleep_until_ns(wake_ns);
            let n = self.n;
            let t_s = self.last_t_s + self.plan.period_s();
            self.controller.warm_up(
                t_s,
                &self.last_y[..n],
                &mut self.warm_v[..n],
                &mut self.warm_g[..n],
            );
        }
        let spin = WaitPlan::new(WaitStrategy::Spin, Duration::ZERO);
        t.wait_output(clock, &spin, expected_ns, due_ns)
    }

    /// The loop (see the module docs), serving the plant of `descriptor` answered by `hello`.
    pub fn run_loop<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        descriptor: PlantDescriptor,
        hello: ControllerHello,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        let lockstep = descriptor.flags & DESCRIPTOR_FLAG_LOCKSTEP != 0;
        let waits = Waits::new(lockstep, &self.plan.loop_cfg);
        // The watchdog is a real-time rule.
        let watchdog_ns = if lockstep {
            0
        } else {
            self.watchdog_ticks * descriptor.period_ns
        };
        self.note_run(descriptor.run_id);
        self.serve(&descriptor);
        let mut s = Serving {
            d: descriptor,
            hello,
            last: None,
            expected_ns: 0,
            last_recv_ns: clock.now_ns(),
        };
        loop {
            if stop.requested() {
                return Ok(LoopEnd::Stopped);
            }
            let r = self.wait_sample(t, &clock, &waits, &s)?;
            let Some(first) = r.value else {
                if let Some(end) = self.no_sample(t, core, &mut s, lockstep, watchdog_ns)? {
                    return Ok(end);
                }
                continue;
            };
            let Some((y, t_recv)) = self.drain(t, core, &clock, &s, first, r.at_ns)? else {
                continue;
            };
            if let Some(end) = self.plan.schedule.controller_stall_end(y.seq) {
                let clk = t.peer_clock();
                if self.injected_stall(&clock, clk, &mut s, &y, t_recv, end, lockstep, stop) {
                    return Ok(LoopEnd::Finished);
                }
                continue;
            }
            if let Some(end) = self.answer_sample(t, core, &clock, &mut s, &y, t_recv, lockstep)? {
                return Ok(end);
            }
        }
    }

    /// Waits for the next sample of the plant being served: on the plant's grid in real time
    /// (skipping grid points whose answer would already be too late), in slices otherwise.
    fn wait_sample<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        clock: &MonotonicClock,
        waits: &Waits,
        s: &Serving,
    ) -> Result<Received<PlantOutput>, TransportError> {
        let now = clock.now_ns();
        match s.last {
            Some(_) if !waits.lockstep => {
                let mut expected_ns = s.expected_ns;
                while expected_ns + s.d.command_budget_ns <= now {
                    expected_ns += s.d.period_ns;
                }
                let due_ns = expected_ns + s.d.command_budget_ns;
                if waits.strategy == WaitStrategy::Predict {
                    self.predict(t, clock, expected_ns, due_ns)
                } else {
                    t.wait_output(clock, &waits.plan, expected_ns, due_ns)
                }
            }
            Some(_) => t.wait_output(clock, &waits.plan, now, now + WAIT_SLICE_NS),
            None => t.wait_output(clock, &waits.first, now, now + WAIT_SLICE_NS),
        }
    }

    /// A wake-up without a sample: answer a re-published descriptor, take a new plant while ours
    /// is lost, ask after the peer, run the watchdog and the plant timeout. `Some` ends the loop.
    fn no_sample<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        s: &mut Serving,
        lockstep: bool,
        watchdog_ns: u64,
    ) -> Result<Option<LoopEnd>, TransportError> {
        let now = MonotonicClock.now_ns();
        let descriptor = if self.lost || s.last.is_none() {
            t.receive_descriptor()?
        } else {
            None
        };
        if let Some(nd) = descriptor {
            if nd.run_id == s.d.run_id {
                // The plant re-publishes its descriptor until it sees our hello: answer again
                // (before its first sample).
                if s.last.is_none() {
                    t.publish_hello(&s.hello)?;
                }
            } else if self.lost
                && let Some(h) = self.take_new_plant(t, core, &nd, lockstep)?
            {
                // A new plant announced itself while ours was lost.
                self.serve(&nd);
                *s = Serving {
                    d: nd,
                    hello: h,
                    last: None,
                    expected_ns: 0,
                    last_recv_ns: now,
                };
            }
        }
        self.poll_peer(t, core)?;
        let gone = |detail: String, t_s: f64| {
            Some(LoopEnd::Aborted(Aborted::new(
                AbortReason::PlantGone(detail),
                t_s,
            )))
        };
        if watchdog_ns == 0 {
            let silent = Self::plant_silent(t, now, s.last_recv_ns, self.plant_timeout_ns())?;
            return Ok(silent.map(|why| LoopEnd::Aborted(Aborted::new(why, self.last_t_s))));
        }
        if let Some(l) = s.last
            && !self.lost
            && now.saturating_sub(s.last_recv_ns) >= watchdog_ns
        {
            self.trip(t, core, l);
        }
        // The plant left cleanly without a LAST sample: nothing to wait for.
        if self.plant_left(t, core, self.lost || s.last.is_none(), now, watchdog_ns)? {
            return Ok(gone(
                "the plant's output publisher left the loop without a LAST sample".into(),
                self.last_t_s,
            ));
        }
        // Lost (or never heard) for the whole --plant-timeout: give up.
        if now.saturating_sub(s.last_recv_ns) >= self.plant_timeout_ns() {
            return Ok(gone(
                format!(
                    "no sample for {:.1} s (--plant-timeout), and no new plant",
                    (now - s.last_recv_ns) as f64 * 1e-9
                ),
                self.last_t_s,
            ));
        }
        Ok(None)
    }

    fn plant_timeout_ns(&self) -> u64 {
        fuzzloop_rt::clock::duration_ns(self.plant_timeout)
    }

    /// Drains the queue: every sample is checked; the newest valid one is returned, to be
    /// answered. At most OUTPUT_DRAIN_MAX per wake-up: a flooding publisher that refills the queue
    /// as fast as it is read cannot hold the tick here (the rest waits for the next wake, where it
    /// is checked and counted as any sample).
    fn drain<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        clock: &MonotonicClock,
        s: &Serving,
        first: PlantOutput,
        at_ns: u64,
    ) -> Result<Option<(PlantOutput, u64)>, TransportError> {
        let n = self.n;
        let mut best: Option<(PlantOutput, u64)> = None;
        if !self.stall_carry {
            self.gap_memory.clear_drained();
        }
        let mut check_last = s.last;
        let mut next = Some((first, at_ns));
        // The plant's clock in ours (one host: the same; over zenoh: estimated): `future` is
        // judged against the latest instant the plant's clock can show (PROTOCOL.md, "Over
        // zenoh").
        let clk = t.peer_clock();
        let mut drained = 0usize;
        while let Some((y, at)) = next {
            drained += 1;
            match self.classify(core, &y, &s.d, check_last, clk.latest_peer_now(at)) {
                Ok(()) => {
                    if let Some((older, _)) = &best {
                        self.superseded += 1;
                        // Its y is the gap rule's, if the newest is answered after a gap.
                        self.gap_memory.keep(older.seq, &older.y[..n]);
                    }
                    best = Some((y, at));
                    check_last = Some(LastOutput {
                        seq: y.seq,
                        deadline_ns: y.deadline_ns,
                    });
                }
                Err(reason) => core.reject(reason, y.seq, y.t_plant_s),
            }
            next = if drained < OUTPUT_DRAIN_MAX {
                t.receive_output()?.map(|y| (y, clock.now_ns()))
            } else {
                None
            };
        }
        Ok(best)
    }

    /// `--inject stall-controller`: sample `y` is not answered. It stays in the gap rule's
    /// memory, as in the queue of a controller that is away; in real time the controller really
    /// stops until the stall's `end`. True when `y` was the plant's LAST sample.
    fn injected_stall(
        &mut self,
        clock: &MonotonicClock,
        clk: PeerClock,
        s: &mut Serving,
        y: &PlantOutput,
        t_recv: u64,
        end: u64,
        lockstep: bool,
        stop: &Shutdown,
    ) -> bool {
        let period_ns = s.d.period_ns;
        self.injected.controller_stalled += 1;
        self.gap_memory.keep(y.seq, &y.y[..self.n]);
        self.stall_carry = true;
        s.last = Some(LastOutput {
            seq: y.seq,
            deadline_ns: y.deadline_ns,
        });
        s.last_recv_ns = t_recv;
        // The plant's deadline on our clock (the receive instant while the offset is unknown).
        let deadline = clk.to_local(y.deadline_ns).unwrap_or(t_recv);
        s.expected_ns = deadline + period_ns;
        if y.flags & OUTPUT_FLAG_LAST != 0 {
            return true;
        }
        if !lockstep {
            let until = deadline + (end - y.seq) * period_ns;
            crate::loop_core::stall_until(clock, until, stop);
            s.last_recv_ns = clock.now_ns();
        }
        false
    }

    /// Answers sample `y` (received at `t_recv`): the law through the gap rule, the command
    /// published, then, off the critical path, the bookkeeping and the record. `Some` ends the
    /// loop (the plant's LAST sample answered, or the law left its bound).
    fn answer_sample<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        core: &mut LoopCore<Loss>,
        clock: &MonotonicClock,
        s: &mut Serving,
        y: &PlantOutput,
        t_recv: u64,
        lockstep: bool,
    ) -> Result<Option<LoopEnd>, TransportError> {
        self.stall_carry = false;
        if self.lost {
            self.resume(core, y.seq, s.d.run_id);
        }
        if core.peer_pending() {
            self.poll_peer(t, core)?;
        }
        // What the plant applied over the tick before y (checked: a known kind).
        if let Some(a) = y.applied() {
            self.applied = a;
        }
        // x̂ as the controller has it when it computes this command.
        self.xhat.copy_from_slice(self.controller.xhat());
        let t0 = clock.now_ns();
        let gap = match self.step_law(y, &s.d, lockstep) {
            Ok(g) => g,
            Err(e) => {
                return Ok(Some(LoopEnd::Aborted(Aborted::new(
                    AbortReason::Unbounded(format!("controller step failed: {e}")),
                    y.t_plant_s,
                ))));
            }
        };
        let t1 = clock.now_ns();
        let last_sample = y.flags & OUTPUT_FLAG_LAST != 0;
        let n = self.n;
        let mut cmd = Command {
            run_id: s.d.run_id,
            seq: y.seq,
            t_recv_ns: t_recv,
            t_pub_ns: 0,
            compute_ns: t1 - t0,
            n_inputs: n as u32,
            flags: if last_sample { COMMAND_FLAG_LAST } else { 0 }
                | if gap.frozen { COMMAND_FLAG_FROZEN } else { 0 },
            v: [0.0; MAX_INPUTS],
        };
        cmd.v[..n].copy_from_slice(&self.v[..n]);
        cmd.t_pub_ns = clock.now_ns();
        t.publish_command(&cmd)?;

        // Off the critical path: bookkeeping.
        self.after_answer(y, &gap, t1 - t0);
        if core.first_ns == 0 {
            core.first_ns = t_recv;
            core.start_ns = y.deadline_ns;
        }
        // The plant's stamps on our clock: the same on one host; over zenoh mapped with the
        // estimated offset, and the one-way figure (two clocks) not recorded.
        let clk = t.peer_clock();
        if clk.shared() {
            core.record(Y_ONEWAY, y.deadline_ns, t_recv.saturating_sub(y.t_pub_ns));
        }
        core.record(COMPUTE, y.deadline_ns, t1 - t0);
        self.controller.reference(y.t_plant_s, &mut self.yr[..n]);
        let deadline = clk.to_local(y.deadline_ns);
        if !lockstep
            && let Some(deadline) = deadline
            && cmd.t_pub_ns > deadline + s.d.command_budget_ns
        {
            core.late_commands += 1;
        }
        core.mark_valid();
        core.push_row(
            y.seq,
            &[
                &[y.t_plant_s],
                &self.yr[..n],
                &y.y[..n],
                &self.xhat,
                &self.v[..n],
            ],
            0,
            y.run_id,
        );
        s.last = Some(LastOutput {
            seq: y.seq,
            deadline_ns: y.deadline_ns,
        });
        self.last_y[..n].copy_from_slice(&y.y[..n]);
        s.expected_ns = deadline.unwrap_or(t_recv) + s.d.period_ns;
        s.last_recv_ns = t_recv;
        self.last_t_s = y.t_plant_s;
        let names = &self.state_names;
        if let Some(a) = bound_abort(
            "controller",
            self.controller.state(),
            self.plan.bound,
            y.t_plant_s,
            |i| {
                names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("state[{i}]"))
            },
        ) {
            return Ok(Some(LoopEnd::Aborted(a)));
        }
        core.status(y.seq, y.t_plant_s);
        // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
        t.idle()?;
        Ok(last_sample.then_some(LoopEnd::Finished))
    }

    /// The law's answer to `y` through the gap rule, into `self.v`: the gap rule's view of the
    /// ticks since the last answer (none without a gap), its catch-up bounded in time.
    fn step_law(
        &mut self,
        y: &PlantOutput,
        d: &PlantDescriptor,
        lockstep: bool,
    ) -> Result<GapDone, L::Error> {
        let n = self.n;
        let budget_ns = (CATCHUP_BUDGET_PERIODS * d.period_ns).max(CATCHUP_BUDGET_MIN_NS);
        if let Some(m) = self.late_mirror.as_mut() {
            m.replay_to(&self.plan.schedule, y.seq);
        }
        let view = GapView {
            memory: &self.gap_memory,
            mirror: self.late_mirror.as_ref(),
            applied: &self.applied,
            watchdog_ticks: u64::from(d.watchdog_ticks),
            safe_rule: self.safe_rule,
            // Lockstep has no deadline to answer by: the gap rule alone bounds the catch-up.
            catchup_limit: if lockstep {
                u64::MAX
            } else {
                budget_ns / (CATCHUP_COST_FACTOR * self.tick_cost_ns.max(1))
            },
            n,
        };
        self.controller
            .answer(y.seq, y.t_plant_s, &y.y[..n], &view, &mut self.v[..n])
    }

    /// The bookkeeping after an answer: the step's cost per tick integrated, the gap rule's
    /// memory and the late-command mirror, the gap counts, the adaptation's resume countdown.
    fn after_answer(&mut self, y: &PlantOutput, gap: &GapDone, step_ns: u64) {
        let n = self.n;
        self.tick_cost_ns = step_ns / (gap.caught_up + 1);
        self.gap_memory.sent(y.seq, &self.v[..n]);
        if let Some(m) = self.late_mirror.as_mut() {
            m.sent(&self.plan.schedule, y.seq, &self.v[..n]);
            m.replay_to(&self.plan.schedule, y.seq + 1);
        }
        if gap.gap > 0 {
            self.gaps.answers += 1;
            self.gaps.longest = self.gaps.longest.max(gap.gap);
            self.gaps.ticks_caught_up += gap.caught_up;
            self.gaps.beyond_catchup += u64::from(gap.beyond_catchup);
            self.gaps.aligned += u64::from(gap.aligned);
        }
        if self.resume_left > 0 {
            self.resume_left -= 1;
            if self.resume_left == 0 {
                self.controller.set_adaptation_frozen(false);
            }
        }
    }

    fn loss_text(&self, l: &Loss) -> String {
        let peer = crate::loop_core::peer_text("plant", l);
        let mut s = format!(
            "tick {} (t = {:.3} s): no valid sample for {} periods since seq {}; adaptation froze; {peer}",
            l.tick, l.t_s, self.watchdog_ticks, l.last_seq
        );
        if let Some(r) = l.picked_up {
            s += &format!("; picked up a new plant, run {r:#018x} (observer reset)");
        }
        match l.resumed_seq {
            Some(q) => {
                s += &format!(
                    "; answered again from seq {q}, adaptation after {} more samples",
                    self.watchdog_ticks
                )
            }
            None => s += "; no plant came back",
        }
        s
    }
}

impl<L: ControlLaw> Role for ControllerRole<L> {
    const DAEMON: &'static str = "controller-daemon";
    const ROLE: &'static str = "controller";
    const PEER: &'static str = "plant";
    const CORE_FIELD: &'static str = "loop.controller_core";
    const PHASES: &'static [&'static str] = &CONTROLLER_PHASES;
    const REJECT_REASONS: &'static [&'static str] = &REJECT_REASONS;
    type Link = AnyController;
    type Trip = Loss;
    type Fields = ControllerFields;
    type Entry = ControllerLoss;

    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn core(&self) -> usize {
        self.plan.loop_cfg.controller_core
    }

    fn csv_header(&self) -> (Vec<String>, &'static [&'static str]) {
        let n = self.n;
        let mut h = vec!["t".to_string()];
        h.extend((1..=n).map(|i| format!("yr{i}")));
        h.extend((1..=n).map(|i| format!("y{i}")));
        for (i, &m) in self.controller.orders().iter().enumerate() {
            h.extend((1..=m).map(|j| format!("xh{}{j}", i + 1)));
        }
        h.extend((1..=n).map(|i| format!("v{i}")));
        (h, &[])
    }

    fn capacity(&self) -> usize {
        // Room for the run's ticks, and a margin for a plant that runs a little longer.
        (self.plan.ticks + self.plan.ticks / 10 + 16) as usize
    }

    fn open(&self) -> Result<AnyController, TransportError> {
        // `--transport`: iceoryx2 (its options from the environment), UDP, Unix datagrams, or
        // zenoh (the config's [zenoh] table with the environment's overrides).
        fuzzloop_transport::select::open_controller_with(
            self.plan.transport,
            &self.plan.loop_cfg.name,
            self.plan.wait() == WaitStrategy::Blocking,
            &self.plan.zenoh,
        )
    }

    fn run(
        &mut self,
        link: &mut AnyController,
        core: &mut LoopCore<Loss>,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let loop_name = self.plan.loop_cfg.name.clone();
        eprintln!(
            "controller-daemon: {} ({}) on loop `{loop_name}`, wait {}, core {}; waiting for a plant (up to {})",
            self.plan.name,
            self.controller.method(),
            self.plan.loop_cfg.wait,
            self.core(),
            fuzzloop_rt::duration::format_duration(self.plant_timeout)
        );
        let expected = self.expected;
        let hs = controller_side(
            link,
            &expected,
            self.controller_id,
            self.plant_timeout,
            stop,
            &loop_name,
        )?;
        match hs {
            ControllerEnd::Stopped => Ok(LoopEnd::Stopped),
            ControllerEnd::TimedOut => {
                let seen = link
                    .describe_absent_plant()
                    .map(|s| format!("; {s}"))
                    .unwrap_or_default();
                Ok(LoopEnd::Aborted(Aborted::new(
                    AbortReason::PlantTimeout(format!(
                        "no plant announced itself on loop `{loop_name}` within {}{seen} (is the plant, plant-daemon or your own, running with the same loop name and the same FUZZLOOP_IOX_PREFIX / FUZZLOOP_IOX_ROOT? see protocol/PROTOCOL.md)",
                        fuzzloop_rt::duration::format_duration(self.plant_timeout)
                    )),
                    0.0,
                )))
            }
            ControllerEnd::Refused(d, m) => {
                self.handshake_run_id = d.run_id;
                self.plant_name = d.name().map(str::to_string);
                eprintln!("controller-daemon: {m}");
                // Linger until the plant has read the refusal and left (at most 2 s).
                let until = monotonic_ns() + 2_000_000_000;
                while monotonic_ns() < until && link.peer_present()? && !stop.requested() {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Ok(LoopEnd::Aborted(Aborted::new(
                    AbortReason::ProtocolMismatch(m.to_string()),
                    0.0,
                )))
            }
            ControllerEnd::Accepted(d, hello) => {
                self.handshake_run_id = d.run_id;
                self.plant_name = d.name().map(str::to_string);
                let lockstep = d.flags & DESCRIPTOR_FLAG_LOCKSTEP != 0;
                if lockstep != self.plan.lockstep {
                    eprintln!(
                        "controller-daemon: note: the plant runs {}; following it",
                        if lockstep {
                            "in lockstep"
                        } else {
                            "in real time"
                        }
                    );
                }
                self.mode = Mode::of(lockstep);
                eprintln!(
                    "controller-daemon: accepted plant `{}`, run {:#018x}",
                    self.plant_name.as_deref().unwrap_or("?"),
                    d.run_id
                );
                // The watchdog: K periods without a sample freeze the adaptation; a new plant
                // must match what the handshake checked. Off in lockstep.
                self.arm_watchdog();
                self.run_loop(link, core, d, hello, stop)
            }
        }
    }

    fn poll_peer(link: &mut AnyController) -> Result<Option<PeerState>, TransportError> {
        link.poll_peer_state()
    }

    fn link_name(link: &AnyController) -> &'static str {
        link.name()
    }

    fn link_shares_clock(link: &AnyController) -> bool {
        link.peer_clock().shared()
    }

    fn run_id(&self) -> u64 {
        // After a new plant was picked up, the latest.
        self.run_ids
            .last()
            .copied()
            .unwrap_or(self.handshake_run_id)
    }

    fn mode(&self) -> Mode {
        self.mode
    }

    fn watchdog_fault(&self, core: &LoopCore<Loss>) -> Option<Fault> {
        core.trips.fault(
            FaultKind::PlantLost,
            Some(self.watchdog_ticks),
            |l| (l.tick, l.t_s),
            |l| self.loss_text(l),
        )
    }

    fn watchdog_entries(&self, core: &LoopCore<Loss>) -> Vec<ControllerLoss> {
        core.trips
            .kept()
            .map(|l| ControllerLoss {
                tick: l.tick,
                t_s: l.t_s,
                last_seq: l.last_seq,
                peer: l.peer.label().to_string(),
                peer_detail: l.peer.to_string(),
                resumed_seq: l.resumed_seq,
                picked_up_run_id: l.picked_up,
            })
            .collect()
    }

    fn fields(&self, _core: &LoopCore<Loss>) -> ControllerFields {
        ControllerFields {
            run_ids: self.run_ids.clone(),
            controller_id: self.controller_id,
            superseded: self.superseded,
            method: self.controller.method().to_string(),
            plant: self.plant_name.clone(),
            gaps: self.gaps,
            limited_ticks: self.controller.limited_ticks().map(<[u64]>::to_vec),
            injected: self.plan.injected(&self.injected),
        }
    }

    fn rejected_what(&self) -> &'static str {
        "samples rejected without touching the controller"
    }

    fn final_counts(&self, core: &LoopCore<Loss>) -> String {
        format!("{} skipped, {} superseded", core.overruns, self.superseded)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn applied(kind: AppliedKind, v0: f64, episode: Option<u64>) -> AppliedCommand {
        let mut v = [0.0; MAX_INPUTS];
        v[0] = v0;
        AppliedCommand {
            v,
            seq: None,
            kind,
            episode_start: episode,
        }
    }

    /// PROTOCOL.md §7's example: K = 3, the commands of ticks 5..9 lost; the sample of tick 11
    /// is the first answered after sample 4.
    #[test]
    fn a_gap_is_rebuilt_from_the_episode_k_and_the_safe_rule() {
        let mut memory = GapMemory::default();
        memory.sent(3, &[3.0]);
        memory.sent(4, &[4.0]);
        memory.keep(9, &[0.9]);
        // Sample 11 says tick 10 was safe, in the episode that began at tick 5.
        let a = applied(AppliedKind::Safe, 0.0, Some(5));
        for (rule, safe_v) in [
            (SafeRule::Zero, [0.0, 0.0, 0.0]),
            // A ramp over 4 ticks from the held 4.0: j = 1, 2, 3 at ticks 7, 8, 9.
            (SafeRule::Ramp { ticks: 4 }, [3.0, 2.0, 1.0]),
        ] {
            let view = GapView {
                memory: &memory,
                mirror: None,
                applied: &a,
                watchdog_ticks: 3,
                safe_rule: rule,
                catchup_limit: u64::MAX,
                n: 1,
            };
            let mut v = [f64::NAN];
            for tick in [5, 6] {
                assert!(!view.applied(tick, &mut v), "tick {tick} held");
                assert_eq!(v[0], 4.0, "the command of episode_start - 1");
            }
            for (tick, want) in [7, 8, 9].into_iter().zip(safe_v) {
                assert!(view.applied(tick, &mut v), "tick {tick} safe");
                assert_eq!(v[0], want, "{rule:?}, tick {tick}");
            }
            let mut y = [f64::NAN];
            assert!(view.sample_y(9, &mut y) && y[0] == 0.9);
            assert!(!view.sample_y(8, &mut y));
        }
    }

    #[test]
    fn a_held_gap_uses_the_held_command_the_sample_names_and_no_episode_the_last_sent() {
        let mut memory = GapMemory::default();
        memory.sent(7, &[7.0]);
        let held = applied(AppliedKind::Held, 6.0, Some(7));
        let view = GapView {
            memory: &memory,
            mirror: None,
            applied: &held,
            watchdog_ticks: 10,
            safe_rule: SafeRule::Zero,
            catchup_limit: u64::MAX,
            n: 1,
        };
        let mut v = [0.0];
        assert!(!view.applied(8, &mut v));
        assert_eq!(v[0], 6.0);
        // K = 10 from tick 7: tick 16 is the K-th without a command.
        assert!(view.applied(16, &mut v));
        assert_eq!(v[0], 0.0);
        // No episode named (a lost sample between two fresh ticks): the last command sent.
        let new = applied(AppliedKind::New, 9.0, None);
        let view = GapView {
            applied: &new,
            ..view
        };
        assert!(!view.applied(8, &mut v));
        assert_eq!(v[0], 7.0);
        // The ring keeps SENT_KEPT commands; an older seq falls back to the newest.
        let mut m = GapMemory::default();
        for s in 0..40u64 {
            m.sent(s, &[s as f64]);
        }
        assert_eq!(m.command_for(Some(30))[0], 30.0);
        assert_eq!(m.command_for(Some(3))[0], 39.0);
        assert_eq!(GapMemory::default().command_for(None)[0], 0.0);
    }
}
