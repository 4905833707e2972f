//! The controller's loop: receive y_k, step the pure [`Controller`], publish v_k.
//!
//! Per sample:
//!
//! 1. wait for it with the configured strategy: `predict` sleeps until the plant's next publish
//!    instant (the previous sample's deadline + T) minus `loop.spin_window`, warms the caches up
//!    with one evaluation of the law (scratch only), then spins until the sample or the plant's
//!    command deadline for that tick (after which an answer is useless); then it moves on to the
//!    next grid point. `spin` polls all the time; `blocking` sleeps in the
//!    transport's event wait. The first sample, whose instant is not known yet, is spun for
//!    (`blocking`: waited for). In lockstep every wait is `blocking`, with no deadline;
//! 2. drain the queue, stamping each sample's receive time and checking every one:
//!    `PlantOutput::check`, the count, and the echo rules (`classify_output`: run id, duplicate,
//!    old, future). A rejected sample is counted by reason and never touches the controller; of
//!    the valid ones the newest is answered, older ones are `superseded`;
//! 3. record `y_oneway` = receive − t_pub_ns; copy x̂ (before the step) into the row;
//! 4. `Controller::step(t_k = sample.t_plant_s, y, v)`, timed as `compute`;
//! 5. publish `Command{run_id, seq (echo), t_recv_ns, t_pub_ns, compute_ns, v}`;
//! 6. store the row (with y_r(t_k), computed after the publish), check the state against
//!    `run.bound`, and stop after the plant's LAST sample.
//!
//! **The watchdog** (issue 6; real time only, armed with [`ControllerLoop::set_watchdog`]): when
//! no valid sample came for K periods (`loop.watchdog_ticks`), the controller freezes its
//! adaptation (θ, ε̂ stop changing; commands carry `COMMAND_FLAG_FROZEN`), asks the transport
//! whether the plant is dead or only slow (iceoryx2's dead-node detection, which also removes a
//! dead plant's resources), reports `plant_lost`, and waits:
//! - samples of the same run come back: they are answered at once, and the adaptation resumes
//!   after K of them;
//! - a new plant (a descriptor with another `run_id`) announces itself: it is checked as at the
//!   handshake and answered with a hello; the observer is reset (x̂ ← x̂(0): the old estimate
//!   described the dead plant's state), θ and ε̂ are kept, and the adaptation resumes K samples
//!   after its first;
//! - the plant's output publisher is gone (it left cleanly, without a LAST sample): the loop
//!   stops (`plant_gone`); a dead plant's publisher does not count as gone, its successor is
//!   waited for;
//! - nothing comes for `--plant-timeout`: the loop stops (`plant_gone`).
//!
//! Without the watchdog (lockstep) the plant is taken for gone when its output publisher
//! disappears, or when no sample came for `--plant-timeout` ([`ControllerLoop::plant_silent`]).
//! Nothing here allocates, locks or prints, except around a watchdog trip (a fault: a line goes
//! to stderr when it trips, when the transport's helper thread has answered the peer question,
//! and when the plant comes back).

use fuzzloop_faults::{PeerInquiry, Rejections, TripLog};
use fuzzloop_protocol::controller_to_plant::{COMMAND_FLAG_FROZEN, COMMAND_FLAG_LAST};
use fuzzloop_protocol::handshake::{self, Expected, check_descriptor};
use fuzzloop_protocol::plant_to_controller::{DESCRIPTOR_FLAG_LOCKSTEP, OUTPUT_FLAG_LAST};
use fuzzloop_protocol::sequence::{LastOutput, OutputMatch, classify_output};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_INPUTS, MAX_OUTPUTS, PlantDescriptor, PlantOutput,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::latency::{LatencySet, PhaseId};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::{StatusBoard, StatusUpdate};
use fuzzloop_transport::{ControllerTransport, PeerState, TransportError, WaitPlan};

use super::files::{Aborted, ControllerRows};
use crate::control::Controller;

/// The latency phases the controller records, in this order.
pub const CONTROLLER_PHASES: [&str; 2] = ["y_oneway", "compute"];

/// Reasons a sample is rejected, as `controller.json`'s `rejected` names them: a NaN or
/// infinite y or t (`non_finite`), `n_outputs` outside 1..=MAX_OUTPUTS (`count_out_of_range`),
/// an unknown flag bit (`unknown_flags`), another check of `PlantOutput::check` (`invalid`),
/// `n_outputs` not the controller's (`wrong_count`), another run's id (`foreign_run`), the last
/// sequence number again (`duplicate`), an older one (`old`), timestamps that cannot be real
/// (`future`).
/// (The first four are [`fuzzloop_faults::CHECK_REASONS`].)
pub const REJECT_REASONS: [&str; 9] =
    fuzzloop_faults::reject_reasons!["wrong_count", "foreign_run", "duplicate", "old", "future",];
const WRONG_COUNT: usize = 4;
const FOREIGN_RUN: usize = 5;
const DUPLICATE: usize = 6;
const OLD: usize = 7;
const FUTURE: usize = 8;

/// How many `plant_lost` events the controller keeps the details of (the last slot always holds
/// the latest).
pub const LOSSES_KEPT: usize = 8;

/// One trip of the controller's watchdog.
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
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEnd {
    /// The plant's LAST sample was answered.
    Finished,
    /// SIGINT/SIGTERM.
    Stopped,
    /// The plant went away, or the controller's state or command became unusable.
    Aborted(Aborted),
}

/// The controller's loop state: everything the ticks touch, allocated before the first.
pub struct ControllerLoop {
    /// The controller.
    pub controller: Controller,
    /// Names of the controller's state entries, for the bound message.
    pub state_names: Vec<String>,
    /// `run.bound`.
    pub bound: f64,
    /// The rows of controller.csv.
    pub rows: ControllerRows,
    /// The phases of [`CONTROLLER_PHASES`].
    pub latency: LatencySet,
    /// Commands published after the plant's command deadline (the controller's view).
    pub late_commands: u64,
    /// Sequence numbers never received.
    pub skipped: u64,
    /// Samples dropped because a newer one was queued.
    pub superseded: u64,
    /// Rejected samples by [`REJECT_REASONS`], and the seq and plant time of the first.
    pub rejected: Rejections<{ REJECT_REASONS.len() }>,
    /// Watchdog trips (`plant_lost`): the count, the first [`LOSSES_KEPT`] − 1 and the latest.
    pub losses: TripLog<Loss, LOSSES_KEPT>,
    /// The plant runs accepted, in order (at most 8 kept): more than one after a new plant was
    /// picked up.
    pub run_ids: [u64; 8],
    /// How many of `run_ids` are set.
    pub n_runs: usize,
    /// K; 0 = off.
    watchdog_ticks: u64,
    /// What the config expects of a plant (to check a new one), and this controller's id.
    expected: Option<(Expected, u64)>,
    /// The watchdog tripped and no valid sample came since.
    lost: bool,
    /// Samples still to answer, after the plant came back, before the adaptation resumes.
    resume_left: u64,
    /// The question about the plant of the latest trip, while unanswered.
    peer: PeerInquiry,
    /// The last answer about a lost plant was `gone`: it left cleanly, without a LAST sample.
    peer_left: bool,
    /// The first sample's receive instant (0 before it), for the CPU figure.
    pub first_recv_ns: u64,
    /// The interval log's start: the first sample's deadline.
    pub start_ns: u64,
    board: StatusBoard,
    status_every: u64,
    ids: [PhaseId; 2],
    n: usize,
    yr: [f64; MAX_OUTPUTS],
    v: [f64; MAX_INPUTS],
    xhat: Vec<f64>,
    last_t_s: f64,
    last_y: [f64; MAX_OUTPUTS],
    warm_v: [f64; MAX_INPUTS],
    warm_g: [f64; MAX_INPUTS],
}

/// What the loop needs to know about the accepted plant and the wait.
#[derive(Debug, Clone, Copy)]
pub struct LoopSetup {
    /// The accepted descriptor.
    pub descriptor: PlantDescriptor,
    /// The hello that accepted it (re-sent while the plant still re-publishes its descriptor).
    pub hello: ControllerHello,
    /// Lockstep (from the descriptor).
    pub lockstep: bool,
    /// The wait strategy.
    pub wait: WaitStrategy,
    /// `loop.spin_window` in ns.
    pub spin_window_ns: u64,
    /// `--plant-timeout` in ns.
    pub plant_timeout_ns: u64,
}

impl ControllerLoop {
    /// Allocates everything for `capacity` samples.
    pub fn new(
        controller: Controller,
        state_names: Vec<String>,
        bound: f64,
        capacity: u64,
        period_s: f64,
        board: StatusBoard,
    ) -> Result<Self, fuzzloop_rt::RtError> {
        let n = controller.n();
        let n_xhat = controller.xhat().len();
        let latency = LatencySet::new(
            &CONTROLLER_PHASES,
            fuzzloop_rt::latency::DEFAULT_MAX_NS,
            capacity as usize + 16,
        )?;
        let id = |name| latency.id(name).expect("phase named in CONTROLLER_PHASES");
        let ids = [id("y_oneway"), id("compute")];
        Ok(ControllerLoop {
            rows: ControllerRows::new(n, n_xhat, capacity as usize),
            xhat: vec![0.0; n_xhat],
            controller,
            state_names,
            bound,
            latency,
            late_commands: 0,
            skipped: 0,
            superseded: 0,
            rejected: Rejections::new(REJECT_REASONS),
            losses: TripLog::default(),
            run_ids: [0; 8],
            n_runs: 0,
            watchdog_ticks: 0,
            expected: None,
            lost: false,
            resume_left: 0,
            peer: PeerInquiry::default(),
            peer_left: false,
            first_recv_ns: 0,
            start_ns: 0,
            board,
            status_every: ((1.0 / period_s).round() as u64).max(1),
            ids,
            n,
            yr: [0.0; MAX_OUTPUTS],
            v: [0.0; MAX_INPUTS],
            last_t_s: 0.0,
            last_y: [0.0; MAX_OUTPUTS],
            warm_v: [0.0; MAX_INPUTS],
            warm_g: [0.0; MAX_INPUTS],
        })
    }

    /// The plant time of the last sample answered.
    pub fn last_t_s(&self) -> f64 {
        self.last_t_s
    }

    /// Arms the watchdog (real time only; lockstep ignores it): K = `watchdog_ticks` periods
    /// (0 = off), what a new plant must match (`expected`), and this controller's id for the
    /// hello that answers it.
    pub fn set_watchdog(&mut self, watchdog_ticks: u32, expected: Expected, controller_id: u64) {
        self.watchdog_ticks = u64::from(watchdog_ticks);
        self.expected = Some((expected, controller_id));
    }

    /// The plant runs accepted, in order.
    pub fn run_ids(&self) -> &[u64] {
        &self.run_ids[..self.n_runs]
    }

    fn note_run(&mut self, run_id: u64) {
        if self.n_runs < self.run_ids.len() && !self.run_ids().contains(&run_id) {
            self.run_ids[self.n_runs] = run_id;
            self.n_runs += 1;
        }
    }

    /// The watchdog trips: freeze the adaptation, say so, and ask whether the plant is dead or
    /// only slow (answered off the loop thread, see [`poll_peer`](Self::poll_peer)). Once per
    /// trip.
    fn trip<T: ControllerTransport>(&mut self, t: &mut T, last: LastOutput, period_s: f64) {
        self.lost = true;
        self.resume_left = 0;
        self.controller.set_adaptation_frozen(true);
        let k = self.watchdog_ticks;
        let loss = Loss {
            tick: last.seq + k,
            t_s: self.last_t_s + k as f64 * period_s,
            last_seq: last.seq,
            peer: PeerState::Unknown,
            resumed_seq: None,
            picked_up: None,
        };
        let slot = self.losses.push(loss);
        eprintln!(
            "controller-daemon: plant_lost at tick {} (t = {:.3} s): no sample for {k} periods; adaptation frozen; waiting for the plant or a new one",
            loss.tick, loss.t_s
        );
        if let Err(e) = self.peer.ask(slot, || t.ask_peer_state()) {
            eprintln!("controller-daemon: cannot ask whether the plant is dead: {e}");
        }
    }

    /// The transport's answer to the last peer question, if it came. Never blocks.
    fn poll_peer<T: ControllerTransport>(&mut self, t: &mut T) -> Result<(), TransportError> {
        if let Some(a) = self.peer.poll(|| t.poll_peer_state())? {
            self.peer_left = a.peer == PeerState::Gone;
            if let Some(l) = self.losses.get_mut(a.slot) {
                l.peer = a.peer;
            }
            eprintln!(
                "controller-daemon: the plant is {} (iceoryx2's dead-node detection answered in {:.1} ms)",
                a.peer, a.took_ms
            );
        }
        Ok(())
    }

    /// After the loop: waits (at most 1 s) for a peer answer still pending, for the report.
    pub fn settle<T: ControllerTransport>(&mut self, t: &mut T) -> Result<(), TransportError> {
        let until = fuzzloop_rt::clock::monotonic_ns() + 1_000_000_000;
        while self.peer.is_pending() && fuzzloop_rt::clock::monotonic_ns() < until {
            self.poll_peer(t)?;
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        Ok(())
    }

    /// A new plant's descriptor while the plant is lost: check it as the handshake does and
    /// answer. Accepted: the observer is reset, and the hello to keep re-sending is returned.
    fn take_new_plant<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        nd: &PlantDescriptor,
        lockstep: bool,
    ) -> Result<Option<ControllerHello>, TransportError> {
        let Some((expected, controller_id)) = self.expected else {
            return Ok(None);
        };
        if (nd.flags & DESCRIPTOR_FLAG_LOCKSTEP != 0) != lockstep {
            return Ok(None);
        }
        let result = check_descriptor(nd, &expected);
        let hello = handshake::hello(nd, &expected, controller_id, &result);
        t.publish_hello(&hello)?;
        if let Err(m) = result {
            eprintln!("controller-daemon: refused a new plant: {m}");
            return Ok(None);
        }
        self.controller.reset_observer();
        self.peer_left = false;
        self.note_run(nd.run_id);
        if let Some(l) = self.losses.latest_mut() {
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

    /// The first valid sample after a trip: the loop runs again; the adaptation resumes after K
    /// samples.
    fn resume(&mut self, seq: u64, run_id: u64) {
        self.lost = false;
        self.peer_left = false;
        self.resume_left = self.watchdog_ticks;
        if let Some(l) = self.losses.latest_mut() {
            l.resumed_seq = Some(seq);
        }
        eprintln!(
            "controller-daemon: plant run {run_id:#018x} answered again at seq {seq}; adaptation resumes after {} samples",
            self.watchdog_ticks
        );
    }

    /// The trips kept, in order.
    pub fn losses_kept(&self) -> impl Iterator<Item = &Loss> {
        self.losses.kept()
    }

    fn loss_text(&self, l: &Loss) -> String {
        let mut s = format!(
            "tick {} (t = {:.3} s): no sample for {} periods since seq {}; adaptation froze; the plant is {}",
            l.tick, l.t_s, self.watchdog_ticks, l.last_seq, l.peer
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

    /// controller.json's `watchdog`: every trip kept.
    pub fn watchdog_report(&self) -> Vec<serde_json::Value> {
        self.losses_kept()
            .map(|l| {
                serde_json::json!({
                    "tick": l.tick,
                    "t_s": l.t_s,
                    "last_seq": l.last_seq,
                    "peer": l.peer.label(),
                    "peer_detail": l.peer.to_string(),
                    "resumed_seq": l.resumed_seq,
                    "picked_up_run_id": l.picked_up,
                })
            })
            .collect()
    }

    /// The "plant is gone" rule, the hook for issue 6's watchdog: its output publisher left, or
    /// no sample came for `timeout_ns` since `since_ns`.
    pub fn plant_silent<T: ControllerTransport>(
        t: &mut T,
        now_ns: u64,
        since_ns: u64,
        timeout_ns: u64,
    ) -> Result<Option<String>, TransportError> {
        if !t.peer_present()? {
            return Ok(Some(
                "plant_gone: the plant's output publisher left the loop without a LAST sample"
                    .into(),
            ));
        }
        if now_ns.saturating_sub(since_ns) >= timeout_ns {
            return Ok(Some(format!(
                "plant_gone: no sample for {} s (--plant-timeout)",
                (now_ns - since_ns) as f64 * 1e-9
            )));
        }
        Ok(None)
    }

    fn check_state(&self, t_s: f64) -> Option<Aborted> {
        let bound = self.bound;
        let s = self.controller.state();
        let i = s.iter().position(|v| !v.is_finite() || v.abs() > bound)?;
        let name = self
            .state_names
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("state[{i}]"));
        let reason = if s[i].is_finite() {
            format!(
                "controller state {name} = {:e} is outside ±{bound:e} (run.bound)",
                s[i]
            )
        } else {
            format!("controller state {name} is not finite ({})", s[i])
        };
        Some(Aborted { reason, t_s })
    }

    fn status(&self, seq: u64, t_s: f64) {
        if !(seq + 1).is_multiple_of(self.status_every) {
            return;
        }
        let mut p99 = [0u64; 2];
        self.latency.quantiles_into(&self.ids, 0.99, &mut p99);
        self.board.publish(&StatusUpdate {
            tick: seq,
            t_s,
            p99_ns: &p99,
            late_commands: self.late_commands,
            overruns: self.skipped,
        });
    }

    /// Classifies `y`; `false` (and counted) when it must not reach the controller.
    #[inline]
    fn accept(
        &mut self,
        y: &PlantOutput,
        d: &PlantDescriptor,
        last: Option<LastOutput>,
        now_ns: u64,
    ) -> bool {
        match self.classify(y, d, last, now_ns) {
            Ok(()) => true,
            Err(reason) => {
                self.rejected.reject(reason, y.seq, y.t_plant_s);
                false
            }
        }
    }

    /// The `faults` of controller.json, one entry per kind: `bad_sample` (rejected samples,
    /// counts per reason in the detail) and `plant_lost` (watchdog trips; `ticks_to_safe` = K,
    /// the periods until the adaptation froze).
    pub fn faults(&self) -> Vec<serde_json::Value> {
        let bad = self
            .rejected
            .fault("samples rejected without touching the controller");
        let lost = self.losses.fault(
            "plant_lost",
            Some(self.watchdog_ticks),
            |l| (l.tick, l.t_s),
            |l| self.loss_text(l),
        );
        bad.into_iter().chain(lost).collect()
    }

    /// `Ok`: the next sample, for the controller; `Err(reason)`: rejected, for the
    /// [`REJECT_REASONS`] index. Counts skipped sequence numbers.
    #[inline]
    fn classify(
        &mut self,
        y: &PlantOutput,
        d: &PlantDescriptor,
        last: Option<LastOutput>,
        now_ns: u64,
    ) -> Result<(), usize> {
        if let Err(e) = y.check() {
            return Err(fuzzloop_faults::check_reason(&e));
        }
        if y.n_outputs as usize != self.n {
            return Err(WRONG_COUNT);
        }
        match classify_output(y, d.run_id, d.period_ns, last, now_ns) {
            OutputMatch::Next { skipped } => {
                self.skipped += skipped;
                Ok(())
            }
            OutputMatch::Duplicate => Err(DUPLICATE),
            OutputMatch::Old => Err(OLD),
            OutputMatch::ForeignRun => Err(FOREIGN_RUN),
            OutputMatch::Future => Err(FUTURE),
        }
    }

    /// The `predict` wait with a cache warm-up: take a sample that is already queued; else sleep
    /// until `expected − spin_window`, then evaluate the control law once at the current state
    /// ([`Controller::law_command`]: scratch only, the state does not move) so that the step's
    /// code and data are in cache again after the sleep, then spin until the sample or `due_ns`.
    ///
    /// On this VM a vCPU that slept for most of a millisecond comes back with cold caches: the
    /// first step after the wake-up costs 3–4× a warm one. The warm-up runs inside the spin
    /// window, which the wait would spend spinning anyway.
    fn predict<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        clock: &MonotonicClock,
        spin: &WaitPlan,
        expected_ns: u64,
        due_ns: u64,
        spin_window_ns: u64,
    ) -> Result<fuzzloop_transport::Received<PlantOutput>, TransportError> {
        if let Some(y) = t.receive_output()? {
            return Ok(fuzzloop_transport::Received {
                value: Some(y),
                at_ns: clock.now_ns(),
            });
        }
        let wake_ns = expected_ns.saturating_sub(spin_window_ns).min(due_ns);
        if wake_ns > clock.now_ns() {
            clock.sleep_until_ns(wake_ns);
            let n = self.n;
            let t_s = self.last_t_s + self.controller.period();
            self.controller.law_command(
                t_s,
                &self.last_y[..n],
                &mut self.warm_v[..n],
                &mut self.warm_g[..n],
            );
        }
        t.wait_output(clock, spin, expected_ns, due_ns)
    }

    /// The loop (see the module docs).
    pub fn run<T: ControllerTransport>(
        &mut self,
        t: &mut T,
        setup: &LoopSetup,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError> {
        let clock = MonotonicClock;
        // The plant being served: a new one replaces it after a loss.
        let mut d = setup.descriptor;
        let mut hello = setup.hello;
        let period_ns = d.period_ns;
        let period_s = period_ns as f64 * 1e-9;
        let slice_ns = 100_000_000;
        let strategy = if setup.lockstep {
            WaitStrategy::Blocking
        } else {
            setup.wait
        };
        let plan = WaitPlan::new(
            strategy,
            std::time::Duration::from_nanos(setup.spin_window_ns),
        );
        let first_plan = WaitPlan::new(
            if strategy == WaitStrategy::Blocking {
                WaitStrategy::Blocking
            } else {
                WaitStrategy::Spin
            },
            std::time::Duration::ZERO,
        );
        let spin_plan = WaitPlan::new(WaitStrategy::Spin, std::time::Duration::ZERO);
        // The watchdog is a real-time rule.
        let watchdog_ns = if setup.lockstep {
            0
        } else {
            self.watchdog_ticks * period_ns
        };
        let (y_oneway, compute) = (self.ids[0], self.ids[1]);
        let n = self.n;
        self.note_run(d.run_id);
        let mut last: Option<LastOutput> = None;
        let mut expected_ns = 0u64;
        let mut last_recv_ns = clock.now_ns();
        loop {
            if stop.requested() {
                return Ok(LoopEnd::Stopped);
            }
            let now = clock.now_ns();
            let r = match last {
                Some(_) if !setup.lockstep => {
                    // The plant's grid: skip grid points whose answer would already be too late.
                    while expected_ns + d.command_budget_ns <= now {
                        expected_ns += period_ns;
                    }
                    let due_ns = expected_ns + d.command_budget_ns;
                    if strategy == WaitStrategy::Predict {
                        self.predict(
                            t,
                            &clock,
                            &spin_plan,
                            expected_ns,
                            due_ns,
                            setup.spin_window_ns,
                        )?
                    } else {
                        t.wait_output(&clock, &plan, expected_ns, due_ns)?
                    }
                }
                Some(_) => t.wait_output(&clock, &plan, now, now + slice_ns)?,
                None => t.wait_output(&clock, &first_plan, now, now + slice_ns)?,
            };
            let Some(first) = r.value else {
                let now = clock.now_ns();
                let descriptor = if self.lost || last.is_none() {
                    t.receive_descriptor()?
                } else {
                    None
                };
                if let Some(nd) = descriptor {
                    if nd.run_id == d.run_id {
                        // The plant re-publishes its descriptor until it sees our hello: answer
                        // again (before its first sample).
                        if last.is_none() {
                            t.publish_hello(&hello)?;
                        }
                    } else if self.lost
                        && let Some(h) = self.take_new_plant(t, &nd, setup.lockstep)?
                    {
                        // A new plant announced itself while ours was lost.
                        d = nd;
                        hello = h;
                        last = None;
                        expected_ns = 0;
                        last_recv_ns = now;
                    }
                }
                self.poll_peer(t)?;
                if watchdog_ns > 0 {
                    if let Some(l) = last
                        && !self.lost
                        && now.saturating_sub(last_recv_ns) >= watchdog_ns
                    {
                        self.trip(t, l, period_s);
                    }
                    // The plant left cleanly without a LAST sample: nothing to wait for.
                    if self.lost && self.peer_left {
                        return Ok(LoopEnd::Aborted(Aborted {
                            reason: "plant_gone: the plant's output publisher left the loop without a LAST sample".into(),
                            t_s: self.last_t_s,
                        }));
                    }
                    // Lost (or never heard) for the whole --plant-timeout: give up.
                    if now.saturating_sub(last_recv_ns) >= setup.plant_timeout_ns {
                        return Ok(LoopEnd::Aborted(Aborted {
                            reason: format!(
                                "plant_gone: no sample for {:.1} s (--plant-timeout), and no new plant",
                                (now - last_recv_ns) as f64 * 1e-9
                            ),
                            t_s: self.last_t_s,
                        }));
                    }
                } else if let Some(why) =
                    Self::plant_silent(t, now, last_recv_ns, setup.plant_timeout_ns)?
                {
                    return Ok(LoopEnd::Aborted(Aborted {
                        reason: why,
                        t_s: self.last_t_s,
                    }));
                }
                continue;
            };
            // Drain the queue: every sample is checked; the newest valid one is answered.
            let mut best: Option<(PlantOutput, u64)> = None;
            let mut check_last = last;
            let mut next = Some((first, r.at_ns));
            while let Some((y, at)) = next {
                if self.accept(&y, &d, check_last, at) {
                    if best.is_some() {
                        self.superseded += 1;
                    }
                    best = Some((y, at));
                    check_last = Some(LastOutput {
                        seq: y.seq,
                        deadline_ns: y.deadline_ns,
                    });
                }
                next = t.receive_output()?.map(|y| (y, clock.now_ns()));
            }
            let Some((y, t_recv)) = best else {
                continue;
            };
            if self.lost {
                self.resume(y.seq, d.run_id);
            }
            if self.peer.is_pending() {
                self.poll_peer(t)?;
            }
            // x̂ as the controller has it when it computes this command.
            self.xhat.copy_from_slice(self.controller.xhat());
            let frozen = self.controller.adaptation_frozen();
            let t0 = clock.now_ns();
            if let Err(e) = self
                .controller
                .step(y.t_plant_s, &y.y[..n], &mut self.v[..n])
            {
                return Ok(LoopEnd::Aborted(Aborted {
                    reason: format!("controller step failed: {e}"),
                    t_s: y.t_plant_s,
                }));
            }
            let t1 = clock.now_ns();
            let last_sample = y.flags & OUTPUT_FLAG_LAST != 0;
            let mut cmd = Command {
                run_id: d.run_id,
                seq: y.seq,
                t_recv_ns: t_recv,
                t_pub_ns: 0,
                compute_ns: t1 - t0,
                n_inputs: n as u32,
                flags: if last_sample { COMMAND_FLAG_LAST } else { 0 }
                    | if frozen { COMMAND_FLAG_FROZEN } else { 0 },
                v: [0.0; MAX_INPUTS],
            };
            cmd.v[..n].copy_from_slice(&self.v[..n]);
            cmd.t_pub_ns = clock.now_ns();
            t.publish_command(&cmd)?;

            // Off the critical path: bookkeeping.
            if self.resume_left > 0 {
                self.resume_left -= 1;
                if self.resume_left == 0 {
                    self.controller.set_adaptation_frozen(false);
                }
            }
            if self.first_recv_ns == 0 {
                self.first_recv_ns = t_recv;
                self.start_ns = y.deadline_ns;
            }
            self.latency
                .record(y_oneway, y.deadline_ns, t_recv.saturating_sub(y.t_pub_ns));
            self.latency.record(compute, y.deadline_ns, t1 - t0);
            self.controller.reference(y.t_plant_s, &mut self.yr[..n]);
            self.rows.push(
                y.seq,
                y.t_plant_s,
                &self.yr[..n],
                &y.y[..n],
                &self.xhat,
                &self.v[..n],
            );
            if !setup.lockstep && cmd.t_pub_ns > y.deadline_ns + d.command_budget_ns {
                self.late_commands += 1;
            }
            last = Some(LastOutput {
                seq: y.seq,
                deadline_ns: y.deadline_ns,
            });
            self.last_y[..n].copy_from_slice(&y.y[..n]);
            expected_ns = y.deadline_ns + period_ns;
            last_recv_ns = t_recv;
            self.last_t_s = y.t_plant_s;
            if let Some(a) = self.check_state(y.t_plant_s) {
                return Ok(LoopEnd::Aborted(a));
            }
            self.status(y.seq, y.t_plant_s);
            // Off the path: let the transport prepare the next send (iceoryx2 loans its slot).
            t.idle()?;
            if last_sample {
                return Ok(LoopEnd::Finished);
            }
        }
    }
}
