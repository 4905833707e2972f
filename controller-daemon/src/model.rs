//! The control law behind the runtime's seam: [`TongLi`] is the pure [`Controller`] with its
//! gap rule ([`fuzzloop_law::GapStepper`], issue 20) as the controller end of a loop sees it
//! ([`fuzzloop_node::ControlLaw`]).

use fuzzloop_law::{Applied, Controller, GapPolicy, GapSource, GapStepper, Reentry, StepError};
use fuzzloop_node::{ControlLaw, GapDone, GapTicks};
use fuzzloop_rt::config::{LoopConfig, ReentryRule};

/// The gap policy of a `[loop]` at period `period_s`: `loop.max_catchup` in ticks, the
/// watchdog's K, `loop.reentry` and the robust term's widening (`loop.reentry_widen`,
/// `loop.reentry_fade`).
pub fn gap_policy(cfg: &LoopConfig, period_s: f64) -> GapPolicy {
    GapPolicy {
        max_catchup: (cfg.max_catchup.as_secs_f64() / period_s).round() as u64,
        watchdog_ticks: u64::from(cfg.watchdog_ticks),
        reentry: match cfg.reentry {
            ReentryRule::Align => Reentry::Align,
            ReentryRule::None => Reentry::None,
        },
        widen: cfg.reentry_widen,
        fade_s: cfg.reentry_fade.as_secs_f64(),
        bound: cfg.reentry_bound,
        envelope_s: cfg.reentry_envelope.as_secs_f64(),
    }
}

/// The Tong–Li controller, for the controller end of a loop: the law and its gap rule.
pub struct TongLi {
    /// The law.
    pub controller: Controller,
    stepper: GapStepper,
    policy: GapPolicy,
}

impl TongLi {
    /// `controller` answering through the gap rule of `policy`.
    pub fn new(controller: Controller, policy: GapPolicy) -> Self {
        let n = controller.orders().len();
        TongLi {
            controller,
            stepper: GapStepper::new(n),
            policy,
        }
    }
}

/// The controller end's view of a gap as the law's gap rule reads it.
struct Source<'a>(&'a dyn GapTicks);

impl GapSource for Source<'_> {
    fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool {
        self.0.sample_y(tick, y)
    }

    fn applied(&self, tick: u64, v: &mut [f64]) -> Applied {
        if self.0.applied(tick, v) {
            Applied::Safe
        } else {
            Applied::Held
        }
    }
}

impl ControlLaw for TongLi {
    type Error = StepError;

    fn has_gap_rule(&self) -> bool {
        true
    }

    fn answer(
        &mut self,
        k: u64,
        t_k: f64,
        y: &[f64],
        gap: &dyn GapTicks,
        v: &mut [f64],
    ) -> Result<GapDone, StepError> {
        // The catch-up is bounded in ticks (loop.max_catchup) and by what the controller end can
        // afford in time.
        let policy = GapPolicy {
            max_catchup: self.policy.max_catchup.min(gap.catchup_limit()),
            ..self.policy
        };
        let o = self
            .stepper
            .answer(&mut self.controller, &policy, k, t_k, y, &Source(gap), v)?;
        Ok(GapDone {
            gap: o.gap,
            caught_up: o.caught_up,
            beyond_catchup: o.beyond_catchup,
            aligned: o.aligned,
            frozen: o.frozen,
        })
    }

    fn forget_answers(&mut self) {
        self.stepper.forget();
    }

    fn limited_ticks(&self) -> Option<&[u64]> {
        (!self.controller.params().actuator().is_empty()).then(|| self.controller.limited_ticks())
    }

    fn orders(&self) -> &[usize] {
        self.controller.orders()
    }

    fn method(&self) -> String {
        self.controller.method().to_string()
    }

    #[inline]
    fn xhat(&self) -> &[f64] {
        self.controller.xhat()
    }

    #[inline]
    fn state(&self) -> &[f64] {
        self.controller.state()
    }

    #[inline]
    fn step(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), StepError> {
        self.controller.step(t_k, y, v)
    }

    #[inline]
    fn warm_up(&mut self, t: f64, y: &[f64], v: &mut [f64], g: &mut [f64]) {
        self.controller.law_command(t, y, v, g)
    }

    #[inline]
    fn reference(&self, t: f64, yr: &mut [f64]) {
        self.controller.reference(t, yr)
    }

    fn set_adaptation_frozen(&mut self, frozen: bool) {
        self.controller.set_adaptation_frozen(frozen)
    }

    fn adaptation_frozen(&self) -> bool {
        self.controller.adaptation_frozen()
    }

    fn reset_observer(&mut self) {
        self.controller.reset_observer()
    }
}
