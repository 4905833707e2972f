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
//! 2. drain the queue to the newest sample (older ones are `superseded`), stamp the receive time,
//!    and check it: `PlantOutput::check`, the count, and the echo rules (`classify_output`: run id,
//!    duplicate, old, future). A rejected sample is counted and never touches the controller;
//! 3. record `y_oneway` = receive − t_pub_ns; copy x̂ (before the step) into the row;
//! 4. `Controller::step(t_k = sample.t_plant_s, y, v)`, timed as `compute`;
//! 5. publish `Command{run_id, seq (echo), t_recv_ns, t_pub_ns, compute_ns, v}`;
//! 6. store the row (with y_r(t_k), computed after the publish), check the state against
//!    `run.bound`, and stop after the plant's LAST sample.
//!
//! The plant is taken for gone when its output publisher disappears, or when no sample came for
//! `--plant-timeout` (the hook for issue 6's watchdogs: [`ControllerLoop::plant_silent`]).
//! Nothing here allocates, locks or prints.

use fuzzloop_protocol::controller_to_plant::COMMAND_FLAG_LAST;
use fuzzloop_protocol::plant_to_controller::OUTPUT_FLAG_LAST;
use fuzzloop_protocol::sequence::{LastOutput, OutputMatch, classify_output};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_INPUTS, MAX_OUTPUTS, PlantDescriptor, PlantOutput,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::latency::{LatencySet, PhaseId};
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::{StatusBoard, StatusUpdate};
use fuzzloop_transport::{ControllerTransport, TransportError, WaitPlan};

use super::files::{Aborted, ControllerRows};
use crate::control::Controller;

/// The latency phases the controller records, in this order.
pub const CONTROLLER_PHASES: [&str; 2] = ["y_oneway", "compute"];

/// Reasons a sample is rejected, as `controller.json`'s `rejected` names them.
pub const REJECT_REASONS: [&str; 6] = [
    "invalid",
    "wrong_count",
    "foreign_run",
    "duplicate",
    "old",
    "future",
];
const INVALID: usize = 0;
const WRONG_COUNT: usize = 1;
const FOREIGN_RUN: usize = 2;
const DUPLICATE: usize = 3;
const OLD: usize = 4;
const FUTURE: usize = 5;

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
    /// Rejected samples by [`REJECT_REASONS`].
    pub rejected: [u64; REJECT_REASONS.len()],
    /// Sequence number and plant time of the first rejected sample.
    pub first_rejected: Option<(u64, f64)>,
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
            rejected: [0; REJECT_REASONS.len()],
            first_rejected: None,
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

    /// The rejected counts by reason, for controller.json.
    pub fn rejected_map(&self) -> std::collections::BTreeMap<String, u64> {
        REJECT_REASONS
            .iter()
            .zip(self.rejected)
            .map(|(k, v)| (k.to_string(), v))
            .collect()
    }

    /// The plant time of the last sample answered.
    pub fn last_t_s(&self) -> f64 {
        self.last_t_s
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
        for (p, id) in p99.iter_mut().zip(self.ids) {
            if let Some(ph) = self.latency.phase(id) {
                *p = ph.histogram().histogram().value_at_quantile(0.99);
            }
        }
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
        let ok = self.classify(y, d, last, now_ns);
        if !ok && self.first_rejected.is_none() {
            self.first_rejected = Some((y.seq, y.t_plant_s));
        }
        ok
    }

    /// The `faults` of controller.json: one aggregated `bad_sample` entry when samples were
    /// rejected.
    pub fn faults(&self) -> Vec<serde_json::Value> {
        let count: u64 = self.rejected.iter().sum();
        match self.first_rejected {
            Some((seq, t_s)) if count > 0 => vec![serde_json::json!({
                "kind": "bad_sample",
                "count": count,
                "first_tick": seq,
                "first_t_s": if t_s.is_finite() { t_s } else { 0.0 },
                "ticks_to_safe": null,
                "detail": format!("samples rejected without touching the controller: {:?}", self.rejected_map()),
            })],
            _ => Vec::new(),
        }
    }

    #[inline]
    fn classify(
        &mut self,
        y: &PlantOutput,
        d: &PlantDescriptor,
        last: Option<LastOutput>,
        now_ns: u64,
    ) -> bool {
        if y.check().is_err() {
            self.rejected[INVALID] += 1;
            return false;
        }
        if y.n_outputs as usize != self.n {
            self.rejected[WRONG_COUNT] += 1;
            return false;
        }
        match classify_output(y, d.run_id, d.period_ns, last, now_ns) {
            OutputMatch::Next { skipped } => {
                self.skipped += skipped;
                true
            }
            OutputMatch::Duplicate => {
                self.rejected[DUPLICATE] += 1;
                false
            }
            OutputMatch::Old => {
                self.rejected[OLD] += 1;
                false
            }
            OutputMatch::ForeignRun => {
                self.rejected[FOREIGN_RUN] += 1;
                false
            }
            OutputMatch::Future => {
                self.rejected[FUTURE] += 1;
                false
            }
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
        let d = &setup.descriptor;
        let period_ns = d.period_ns;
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
        let (y_oneway, compute) = (self.ids[0], self.ids[1]);
        let n = self.n;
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
            let Some(mut y) = r.value else {
                let now = clock.now_ns();
                if last.is_none() {
                    // The plant re-publishes its descriptor until it sees our hello: answer again.
                    if let Some(again) = t.receive_descriptor()?
                        && again.run_id == d.run_id
                    {
                        t.publish_hello(&setup.hello)?;
                    }
                }
                if let Some(why) = Self::plant_silent(t, now, last_recv_ns, setup.plant_timeout_ns)?
                {
                    return Ok(LoopEnd::Aborted(Aborted {
                        reason: why,
                        t_s: self.last_t_s,
                    }));
                }
                continue;
            };
            let mut t_recv = r.at_ns;
            while let Some(newer) = t.receive_output()? {
                self.superseded += 1;
                y = newer;
                t_recv = clock.now_ns();
            }
            if !self.accept(&y, d, last, t_recv) {
                continue;
            }
            // x̂ as the controller has it when it computes this command.
            self.xhat.copy_from_slice(self.controller.xhat());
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
                flags: if last_sample { COMMAND_FLAG_LAST } else { 0 },
                v: [0.0; MAX_INPUTS],
            };
            cmd.v[..n].copy_from_slice(&self.v[..n]);
            cmd.t_pub_ns = clock.now_ns();
            t.publish_command(&cmd)?;

            // Off the critical path: bookkeeping.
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
