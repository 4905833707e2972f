//! The loop in virtual time (contract.md, Additions, "Virtual time"), for `sim --inject`: what
//! the plant and the controller do at each tick when faults are injected, with the plant's
//! watchdog and safe state exactly as plant-daemon has them, and the controller answering through
//! the gap rule ([`fuzzloop_law::GapStepper`]).
//!
//! Per tick k, t_k = k·T:
//!
//! - the plant, unless stalled, publishes y_k; the sample is lost with `drop-y`'s probability,
//!   and is delivered after `delay-y` and its jitter;
//! - the controller, unless stalled, answers a delivered sample at once (its compute takes no
//!   time); a stalled controller leaves the sample in its queue (the `plant-output` buffer of
//!   PROTOCOL.md §2: the newest samples, the answered one among them), and the samples still in
//!   it when it answers again are the gap's drained samples;
//! - the command is lost with `drop-v`'s probability, and is delivered after `delay-v` and its
//!   jitter; it applies if it arrives before t_k + `command_deadline`·T. A late one is
//!   discarded (`loop.late_policy = "discard"`, the default), or, with `"apply-next"`, it can
//!   apply at a later tick: at each tick the plant applies the newest delivered command that has
//!   arrived by that tick's deadline and is newer than the one it applies
//!   ([`fuzzloop_faults::inject::LateQueue`], shared with plant-daemon's lockstep loop);
//! - with `loop.delay_feed = "applied"`, an answered tick over which the plant applied another
//!   command than the answer (a late one, or a held one) is re-integrated from t_k with the
//!   applied command ([`Controller::step_applied`]), as a controller that learns it from the next
//!   sample would; the default `"own"` keeps the controller's own command (docs/tolerance.md);
//! - a plant that got no command for tick k (or was stalled) holds the previous one; at the K-th
//!   such tick in a row it applies its safe command (`loop.safe_command`) until a command
//!   applies again, as plant-daemon's watchdog does (`tools/node/src/plant_end.rs`).
//!
//! With nothing injected every sample is answered and every command applies: the loop is
//! exactly `sim`'s plain one. Everything is allocated in [`VirtualLoop::new`].

pub use fuzzloop_controller::model::gap_policy;
use fuzzloop_faults::inject::{LateQueue, Schedule};
use fuzzloop_law::{Applied, Controller, GapOutcome, GapPolicy, GapSource, GapStepper, StepError};
use fuzzloop_rt::config::{DelayFeed, LatePolicy, LoopConfig, SafeCommand};

/// What the plant applied over tick k, as [`VirtualLoop::tick`] reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickKind {
    /// The controller's answer to sample k.
    New,
    /// An older command held (no command for k in time).
    Held,
    /// The safe command.
    Safe,
}

/// The counts of one run in virtual time, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Ticks the plant was stalled.
    pub plant_stalled: u64,
    /// Ticks the controller was stalled.
    pub controller_stalled: u64,
    /// Output samples lost.
    pub dropped_y: u64,
    /// Commands lost.
    pub dropped_v: u64,
    /// Commands that arrived after their own tick's deadline (discarded, or with
    /// `apply-next` applied later if nothing newer overtook them).
    pub late_v: u64,
    /// With `apply-next`: ticks at which the plant applied a command older than the tick's own.
    pub applied_late: u64,
    /// With `delay_feed = "applied"`: answered ticks re-integrated with the applied command.
    pub refed: u64,
    /// Ticks the plant held an older command.
    pub held: u64,
    /// Ticks the plant applied its safe command.
    pub safe: u64,
    /// Watchdog trips (entries into the safe state), and the first one's tick.
    pub trips: u64,
    /// The first trip's tick.
    pub first_trip: Option<u64>,
    /// Answers that followed a gap, the longest gap, and the alignments done.
    pub gaps: u64,
    /// The longest gap, in ticks.
    pub max_gap: u64,
    /// Gaps longer than `loop.max_catchup` (not integrated).
    pub beyond_catchup: u64,
    /// Re-entries aligned.
    pub aligned: u64,
}

/// The plant's side (watchdog, safe state, the applied commands' history) and the controller's
/// queue and gap memory, over one run.
#[derive(Debug)]
pub struct VirtualLoop {
    sched: Schedule,
    policy: GapPolicy,
    stepper: GapStepper,
    k_watchdog: u64,
    deadline_s: f64,
    safe_rule: SafeCommand,
    period_s: f64,
    /// The command the plant applies over the current tick.
    v: Vec<f64>,
    /// The controller's answer of this tick.
    v_new: Vec<f64>,
    late_policy: LatePolicy,
    delay_feed: DelayFeed,
    /// `apply-next`'s commands in flight.
    late: LateQueue,
    /// The command `apply-next` picked, and the controller's state before its step.
    v_pick: Vec<f64>,
    snap: Vec<f64>,
    misses: u64,
    safe_since: Option<u64>,
    safe_v0: Vec<f64>,
    hist: History,
    counts: Counts,
}

/// What the controller's gap rule reads: the plant's applied commands and the queue.
#[derive(Debug)]
struct History {
    n: usize,
    /// Ring of what the plant applied per tick: `v[(k % r)·n ..]`, `safe[k % r]`.
    v: Vec<f64>,
    safe: Vec<bool>,
    /// Ring of the samples delivered to a stalled controller: (tick, y).
    queue_ticks: Vec<u64>,
    queue_y: Vec<f64>,
    queue_len: usize,
    queue_head: usize,
}

impl VirtualLoop {
    /// A loop of `n` inputs with the `[loop]` settings `cfg` at period `period_s`, injecting
    /// `sched`.
    pub fn new(n: usize, cfg: &LoopConfig, period_s: f64, sched: Schedule) -> Self {
        let policy = gap_policy(cfg, period_s);
        let r = policy.max_catchup as usize + 2;
        // The buffer holds the newest samples; the answered one is among them.
        let q = fuzzloop_protocol::services::PLANT_OUTPUT.subscriber_max_buffer_size - 1;
        let late = LateQueue::new(n, &sched);
        VirtualLoop {
            late,
            late_policy: cfg.late_policy,
            delay_feed: cfg.delay_feed,
            v_pick: vec![0.0; n],
            snap: Vec::new(),
            sched,
            policy,
            stepper: GapStepper::new(n),
            k_watchdog: u64::from(cfg.watchdog_ticks),
            deadline_s: cfg.command_deadline * period_s,
            safe_rule: cfg.safe_command,
            period_s,
            v: vec![0.0; n],
            v_new: vec![0.0; n],
            misses: 0,
            safe_since: None,
            safe_v0: vec![0.0; n],
            hist: History {
                n,
                v: vec![0.0; r * n],
                safe: vec![false; r],
                queue_ticks: vec![0; q],
                queue_y: vec![0.0; q * n],
                queue_len: 0,
                queue_head: 0,
            },
            counts: Counts::default(),
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The command the plant applies over the tick just run.
    pub fn applied(&self) -> &[f64] {
        &self.v
    }

    /// Tick k with the plant's output `y` (its true output at t_k): the faults, the controller's
    /// answer (if it answers), and the plant's watchdog. Afterwards [`VirtualLoop::applied`] is
    /// the command to hold over [t_k, t_k + T].
    pub fn tick(
        &mut self,
        c: &mut Controller,
        k: u64,
        t_k: f64,
        y: &[f64],
    ) -> Result<(TickKind, Option<GapOutcome>), StepError> {
        let mut fresh = false;
        let mut gap = None;
        let mut answered = false;
        if self.sched.plant_stalled(k) {
            self.counts.plant_stalled += 1;
        } else if self.sched.drop_y(k) {
            self.counts.dropped_y += 1;
        } else if self.sched.controller_stalled(k) {
            self.counts.controller_stalled += 1;
            self.hist.enqueue(k, y);
        } else {
            let refeed = self.delay_feed == DelayFeed::Applied;
            if refeed {
                if self.snap.len() != c.state().len() {
                    self.snap.resize(c.state().len(), 0.0);
                }
                self.snap.copy_from_slice(c.state());
            }
            let o = self
                .stepper
                .answer(c, &self.policy, k, t_k, y, &self.hist, &mut self.v_new)?;
            self.hist.queue_len = 0;
            if o.gap > 0 {
                self.counts.gaps += 1;
                self.counts.max_gap = self.counts.max_gap.max(o.gap);
                self.counts.beyond_catchup += u64::from(o.beyond_catchup);
                self.counts.aligned += u64::from(o.aligned);
            }
            // Re-feeding is defined for a plain step (no catch-up before it).
            answered = refeed && o.gap == 0;
            gap = Some(o);
            if self.sched.drop_v(k) {
                self.counts.dropped_v += 1;
            } else {
                let late = self.sched.command_late(k, self.deadline_s);
                if late {
                    self.counts.late_v += 1;
                }
                match self.late_policy {
                    LatePolicy::Discard => fresh = !late,
                    LatePolicy::ApplyNext => self.late.push(k, &self.v_new),
                }
            }
        }
        if self.late_policy == LatePolicy::ApplyNext {
            fresh = false;
            if !self.sched.plant_stalled(k)
                && let Some(i) = self
                    .late
                    .pick(&self.sched, k, self.deadline_s, &mut self.v_pick)
            {
                if i != k {
                    self.counts.applied_late += 1;
                }
                fresh = true;
            }
        }
        let from_pick = self.late_policy == LatePolicy::ApplyNext;
        let kind = self.watchdog(k, fresh, from_pick);
        if answered && self.v != self.v_new {
            // `delay_feed = "applied"`: the tick again from t_k, the observer fed what the plant
            // applied over it.
            c.set_state(&self.snap)?;
            c.step_applied(t_k, y, &self.v, kind == TickKind::Safe)?;
            self.counts.refed += 1;
        }
        self.hist.record(k, &self.v, kind == TickKind::Safe);
        Ok((kind, gap))
    }

    /// plant-daemon's watchdog (`plant_end.rs`): a fresh command applies and ends the safe
    /// state; otherwise the previous command is held, and at the K-th miss in a row the safe
    /// command applies, while it lasts.
    /// `from_pick`: the fresh command is `apply-next`'s pick, not this tick's answer.
    fn watchdog(&mut self, k: u64, fresh: bool, from_pick: bool) -> TickKind {
        if fresh {
            self.v
                .copy_from_slice(if from_pick { &self.v_pick } else { &self.v_new });
            self.misses = 0;
            self.safe_since = None;
            return TickKind::New;
        }
        self.misses += 1;
        if self.safe_since.is_none() && self.misses >= self.k_watchdog {
            self.safe_since = Some(k);
            self.safe_v0.copy_from_slice(&self.v);
            self.counts.trips += 1;
            self.counts.first_trip.get_or_insert(k);
        }
        let Some(since) = self.safe_since else {
            self.counts.held += 1;
            return TickKind::Held;
        };
        self.counts.safe += 1;
        match self.safe_rule {
            SafeCommand::Zero => self.v.fill(0.0),
            SafeCommand::Ramp { ramp } => {
                let r = (ramp.as_secs_f64() / self.period_s).round().max(1.0);
                let f = (1.0 - (k - since + 1) as f64 / r).max(0.0);
                for (v, v0) in self.v.iter_mut().zip(&self.safe_v0) {
                    *v = v0 * f;
                }
            }
        }
        TickKind::Safe
    }
}

impl History {
    /// What the plant applies over tick k.
    fn record(&mut self, k: u64, v: &[f64], safe: bool) {
        let slot = (k % self.safe.len() as u64) as usize;
        self.v[slot * self.n..(slot + 1) * self.n].copy_from_slice(v);
        self.safe[slot] = safe;
    }

    /// A sample delivered to a stalled controller: into its queue, the oldest dropped when full.
    fn enqueue(&mut self, k: u64, y: &[f64]) {
        let cap = self.queue_ticks.len();
        if cap == 0 {
            return;
        }
        let slot = (self.queue_head + self.queue_len) % cap;
        if self.queue_len == cap {
            self.queue_head = (self.queue_head + 1) % cap;
        } else {
            self.queue_len += 1;
        }
        self.queue_ticks[slot] = k;
        self.queue_y[slot * self.n..(slot + 1) * self.n].copy_from_slice(y);
    }
}

impl GapSource for History {
    fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool {
        let cap = self.queue_ticks.len();
        for q in 0..self.queue_len {
            let slot = (self.queue_head + q) % cap;
            if self.queue_ticks[slot] == tick {
                y.copy_from_slice(&self.queue_y[slot * self.n..(slot + 1) * self.n]);
                return true;
            }
        }
        false
    }

    fn applied(&self, tick: u64, v: &mut [f64]) -> Applied {
        let slot = (tick % self.safe.len() as u64) as usize;
        v.copy_from_slice(&self.v[slot * self.n..(slot + 1) * self.n]);
        if self.safe[slot] {
            Applied::Safe
        } else {
            Applied::Held
        }
    }
}
