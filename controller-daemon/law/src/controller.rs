//! The fixed-period controller: one [`Controller::step`] per tick, no clock, no IO.
//!
//! `step(t_k, y_k, v)` integrates the controller's own ODE over [t_k, t_k + T] with y held at y_k
//! (the method of `discretize.rs`), writes into `v` the tick average of the law's command along that
//! integration, and leaves the state at t_k + T. Every buffer is allocated in [`Controller::new`];
//! `step` allocates nothing on its normal path (only an error message allocates).
//!
//! A non-finite input is refused before anything moves, and a step whose result is non-finite is
//! rolled back: after any error the controller is still in the state it had before the call.

use super::discretize::{self, Workspace};
use super::params::{ControllerParams, LimitFeed, Method};
use crate::ParamError;

/// Why one controller step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// The caller passed something unusable (wrong length, non-finite y or t). Nothing was changed.
    #[error("bad input to the controller at t = {t} s: {what}")]
    BadInput {
        /// The tick time t_k.
        t: f64,
        /// What is wrong.
        what: String,
    },
    /// A controller state or the command became non-finite (NaN or ±inf) during the step; the state
    /// was rolled back to t_k. The run should stop.
    #[error("the controller state became non-finite at t = {t} s: {what}")]
    NonFinite {
        /// The (sub)step end time at which it was seen.
        t: f64,
        /// The offending quantity (`xhat[1,2]`, `theta[2,1][3]`, `eps_hat[1]`, `v[1]`).
        what: String,
    },
    /// The Rosenbrock matrix I - hJ was singular or non-finite; the state was rolled back.
    #[error("the Rosenbrock matrix I - hJ is singular or not finite at t = {t} s")]
    Singular {
        /// The substep start time.
        t: f64,
    },
}

/// The Tong–Li controller running at a fixed period.
#[derive(Debug, Clone)]
pub struct Controller {
    params: ControllerParams,
    orders: Vec<usize>,
    method: Method,
    period: f64,
    substeps: usize,
    h: f64,
    s: Vec<f64>,
    s0: Vec<f64>,
    backup: Vec<f64>,
    vbar: Vec<f64>,
    frozen: bool,
    ws: Workspace,
    /// The command sent on the previous tick (the rate limit's reference), once `has_prev`.
    v_prev: Vec<f64>,
    has_prev: bool,
    /// The limited command of this tick.
    v_lim: Vec<f64>,
    /// Ticks on which each input's limit was active.
    limited: Vec<u64>,
    /// The factor W(t) ≥ 1 the robust term's width ς_i is widened by after a re-entry
    /// ([`Controller::widen_robust`]); 1 otherwise.
    widen: f64,
    /// Its fade's time constant, s.
    fade_s: f64,
    /// ς_i as configured.
    varsigma0: Vec<f64>,
    /// The command envelope (the commands sent) ([`Controller::command_envelope`]): per input,
    /// the peak |v_i| of each of the last `ENVELOPE_BUCKETS` buckets of `env_len` ticks,
    /// bucket-major; `env_head` is the bucket being filled, `env_fill` its ticks so far.
    env: Vec<f64>,
    env_len: u64,
    env_head: usize,
    env_fill: u64,
    env_window_s: f64,
    /// The re-entry bound ([`Controller::bound_commands`]): factor c, ticks left, and c·E_i as
    /// it was at the re-entry.
    bound: f64,
    bound_left: u64,
    bound_at: Vec<f64>,
    /// Ticks on which the re-entry bound clipped each input.
    bounded: Vec<u64>,
}

/// The buckets of the command envelope, each a quarter window: it spans 1 to 1.25 windows.
const ENVELOPE_BUCKETS: usize = 5;

impl Controller {
    /// A controller for `params` stepping every `period_s` seconds. Allocates all scratch here.
    /// Refuses a non-positive period (`run.period`), and [`Method::SemiImplicit`] for a subsystem
    /// of order > 2 when the stiffness check fails (`controller.method`, with the measured figure).
    /// The [`ParamError`] names those config fields, so a config reader passes it on unchanged.
    pub fn new(params: &ControllerParams, period_s: f64) -> Result<Self, ParamError> {
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(ParamError::new(
                "run.period",
                format!("must be a finite positive number of seconds, got {period_s}"),
            ));
        }
        let substeps = params.substeps.max(1);
        let h = period_s / substeps as f64;
        if let Err(fig) = discretize::check_semi_implicit(params, h) {
            return Err(ParamError::new(
                "controller.method",
                format!(
                    "semi-implicit (frozen G) is refused for this config: with a subsystem of order > 2 the \
                     stiffness must sit in the G·χ_{{i,m}} term, but at a probe state one frozen-G substep of \
                     h = T/substeps = {h:e} s amplifies by ρ(I + hDJ) = {:.4e} where the L-stable step gives \
                     ρ((I - hJ)⁻¹) = {:.4e} (h·ρ of the Jacobian without the -G diagonal: {:.3e}). \
                     Use method = \"rosenbrock\" (or \"auto\"), or more substeps.",
                    fig.rho_semi, fig.rho_reference, fig.h_rho_rest
                ),
            ));
        }
        let s0 = params.initial_state();
        let n = params.subsystems.len();
        Ok(Controller {
            orders: params.subsystems.iter().map(|s| s.order).collect(),
            method: params.method,
            period: period_s,
            substeps,
            h,
            s: s0.clone(),
            backup: s0.clone(),
            s0,
            vbar: vec![0.0; n],
            frozen: false,
            ws: Workspace::new(params),
            v_prev: vec![0.0; n],
            has_prev: false,
            v_lim: vec![0.0; n],
            limited: vec![0; n],
            widen: 1.0,
            fade_s: 0.0,
            varsigma0: params.subsystems.iter().map(|s| s.varsigma).collect(),
            env: vec![0.0; n * ENVELOPE_BUCKETS],
            env_len: 0,
            env_head: 0,
            env_fill: 0,
            env_window_s: 0.0,
            bound: 0.0,
            bound_left: 0,
            bound_at: vec![0.0; n],
            bounded: vec![0; n],
            params: params.clone(),
        })
    }

    /// The number of subsystems n (= outputs = inputs).
    pub fn n(&self) -> usize {
        self.orders.len()
    }

    /// The orders m_i.
    pub fn orders(&self) -> &[usize] {
        &self.orders
    }

    /// The discretization in use.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Integration substeps per tick.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The tick period T in seconds.
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The parameters the controller was built from (ς_i widened while a re-entry's widening
    /// lasts, [`Controller::widen_robust`]).
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Refuses a tick's input before anything moves: n outputs and `v_len` = n inputs, a finite
    /// t and finite y.
    fn check_input(&self, t: f64, y: &[f64], v_len: usize) -> Result<(), StepError> {
        let n = self.n();
        if y.len() != n || v_len != n {
            return Err(StepError::BadInput {
                t,
                what: format!(
                    "y has {} and v has {v_len} entries; the controller has {n} outputs and inputs",
                    y.len()
                ),
            });
        }
        if !t.is_finite() {
            return Err(StepError::BadInput {
                t,
                what: "t_k is not finite".into(),
            });
        }
        if let Some(i) = y.iter().position(|x| !x.is_finite()) {
            return Err(StepError::BadInput {
                t,
                what: format!("y[{}] = {} is not finite", i + 1, y[i]),
            });
        }
        Ok(())
    }

    /// One tick: y measured at t_k; writes into `v` the command to hold over [t_k, t_k + T] (the
    /// tick average of the law's v along the integration) and advances the internal state to
    /// t_k + T. On error nothing changes (the state is rolled back) and `v` is left untouched.
    pub fn step(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), StepError> {
        let r = self.step_law(t_k, y, v);
        if r.is_ok() {
            if self.bound_left > 0 {
                self.bound_tick(v);
            }
            self.record_envelope(v);
        }
        if self.widen > 1.0 {
            // ς_i(t) = ς_i (1 + (W − 1) e^{−(t − t_r)/τ_f}), one tick further.
            let w = 1.0 + (self.widen - 1.0) * (-self.period / self.fade_s).exp();
            self.set_widening(if w < 1.0 + 1e-9 { 1.0 } else { w });
        }
        r
    }

    /// Keeps the command envelope over a window of `window_s` seconds (0:
    /// none): the peak |v_i| of the commands [`Controller::step`] returned (bounded ones as sent,
    /// [`Controller::bound_commands`]) over the last 1 to 1.25 `window_s` (five buckets of
    /// `window_s`/4 each: four full ones and the newest, filling).
    /// Reading it changes nothing in the law. A new window forgets what was recorded.
    pub fn set_envelope_window(&mut self, window_s: f64) {
        let w = if window_s.is_finite() && window_s > 0.0 {
            window_s
        } else {
            0.0
        };
        if w == self.env_window_s {
            return;
        }
        self.env_window_s = w;
        self.env_len = ((w / (ENVELOPE_BUCKETS - 1) as f64) / self.period).ceil() as u64;
        self.env.fill(0.0);
        self.env_head = 0;
        self.env_fill = 0;
    }

    /// The command envelope of input `i` ([`Controller::set_envelope_window`]): the peak |v_i|
    /// over the window; 0 with no window or nothing recorded yet.
    pub fn command_envelope(&self, i: usize) -> f64 {
        let n = self.n();
        (0..ENVELOPE_BUCKETS)
            .map(|b| self.env[b * n + i])
            .fold(0.0, f64::max)
    }

    fn record_envelope(&mut self, v: &[f64]) {
        if self.env_len == 0 {
            return;
        }
        let n = self.n();
        let head = self.env_head * n;
        for (e, x) in self.env[head..head + n].iter_mut().zip(v) {
            *e = e.max(x.abs());
        }
        self.env_fill += 1;
        if self.env_fill == self.env_len {
            self.env_head = (self.env_head + 1) % ENVELOPE_BUCKETS;
            let head = self.env_head * n;
            self.env[head..head + n].fill(0.0);
            self.env_fill = 0;
        }
    }

    /// Bounds the commands of the next `ticks` steps to |v_i| <= `factor`·E_i, E_i the command
    /// envelope ([`Controller::command_envelope`]) as it is now, before the re-entry's own step
    /// (an input with E_i = 0 is not bounded). It is the gap rule's re-entry bound (issue 20, [`crate::gap`]). Only the
    /// command returned is clipped: the controller's state evolves exactly as without the bound
    /// (its observer keeps the law's own command, as it does on a tick whose command was lost;
    /// feeding it the clipped command, as an actuator limit's tick does with
    /// [`LimitFeed::Limited`], winds the law up while it is clipped, and measured far worse on a
    /// third-order plant). A `factor` that is not finite and > 0, or `ticks` = 0, or no envelope
    /// window, leaves the law unbounded.
    pub fn bound_commands(&mut self, factor: f64, ticks: u64) {
        if factor.is_finite() && factor > 0.0 && ticks > 0 && self.env_len > 0 {
            self.bound = factor;
            self.bound_left = ticks;
            for i in 0..self.n() {
                self.bound_at[i] = factor * self.command_envelope(i);
            }
        }
    }

    /// Ticks on which the re-entry bound clipped each input ([`Controller::bound_commands`]).
    pub fn bounded_ticks(&self) -> &[u64] {
        &self.bounded
    }

    /// One tick under the re-entry bound: clips the command `v` of the step just taken.
    fn bound_tick(&mut self, v: &mut [f64]) {
        // Only the command sent is clipped: the state stays the law's own (its observer keeps the
        // law's v, as on a tick whose command was lost). Re-integrating the tick with the clipped
        // v winds the law up while it is clipped, and it slams when the bound ends: Example 3
        // reached 740× its envelope that way.
        self.bound_left -= 1;
        let mut clipped = false;
        for i in 0..self.n() {
            let b = self.bound_at[i];
            if b > 0.0 && v[i].abs() > b {
                v[i] = v[i].clamp(-b, b);
                self.bounded[i] += 1;
                clipped = true;
            }
        }
        if clipped && self.has_prev {
            self.v_prev.copy_from_slice(v);
        }
    }

    /// Widens the robust term's tanh width (42, 44), ς_i → `factor`·ς_i for every subsystem, from
    /// the next step on, fading back to ς_i with time constant `fade_s`:
    /// ς_i(t) = ς_i·(1 + (W − 1)·e^{−(t − t_r)/τ_f}). It is the gap rule's re-entry after a safe
    /// episode (issue 20, [`crate::gap`]). The law keeps its form; only its steepest gain
    /// ε̂_i/ς_i is lowered while the error the episode left is worked off. A `factor` ≤ 1 (or not
    /// finite) or a non-positive `fade_s` leaves the law as it is.
    pub fn widen_robust(&mut self, factor: f64, fade_s: f64) {
        if factor.is_finite() && factor > 1.0 && fade_s.is_finite() && fade_s > 0.0 {
            self.fade_s = fade_s;
            self.set_widening(factor);
        }
    }

    /// The factor ς_i is widened by now (1 outside a re-entry).
    pub fn robust_widening(&self) -> f64 {
        self.widen
    }

    fn set_widening(&mut self, w: f64) {
        self.widen = w;
        for (sp, v0) in self.params.subsystems.iter_mut().zip(&self.varsigma0) {
            sp.varsigma = v0 * w;
        }
    }

    fn step_law(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), StepError> {
        self.check_input(t_k, y, v.len())?;
        self.backup.copy_from_slice(&self.s);
        for x in self.vbar.iter_mut() {
            *x = 0.0;
        }
        let h = self.h;
        for k in 0..self.substeps {
            let t = t_k + k as f64 * h;
            match self.method {
                Method::SemiImplicit => discretize::semi_implicit_substep(
                    &self.params,
                    &mut self.ws,
                    self.frozen,
                    t,
                    h,
                    y,
                    &mut self.s,
                    &mut self.vbar,
                ),
                Method::Rosenbrock => {
                    if discretize::rosenbrock_substep(
                        &self.params,
                        &mut self.ws,
                        self.frozen,
                        t,
                        h,
                        y,
                        &mut self.s,
                        &mut self.vbar,
                    )
                    .is_err()
                    {
                        self.s.copy_from_slice(&self.backup);
                        return Err(StepError::Singular { t });
                    }
                }
            }
            if let Some(idx) = self.s.iter().position(|x| !x.is_finite()) {
                let what = format!("{} = {}", self.params.state_name(idx), self.s[idx]);
                self.s.copy_from_slice(&self.backup);
                return Err(StepError::NonFinite { t: t + h, what });
            }
        }
        let inv = 1.0 / self.substeps as f64;
        if let Some(i) = self.vbar.iter().position(|x| !x.is_finite()) {
            let bad = self.vbar[i];
            self.s.copy_from_slice(&self.backup);
            return Err(StepError::NonFinite {
                t: t_k + self.period,
                what: format!("v[{}] = {bad}", i + 1),
            });
        }
        for (o, x) in v.iter_mut().zip(self.vbar.iter()) {
            *o = x * inv;
        }
        if !self.params.actuator.is_empty() {
            self.limit(t_k, y, v)?;
        }
        Ok(())
    }

    /// The actuator limit (issue 19) on this tick's command `v`: clamps it to |v_i| <= max_abs
    /// and |v_i − v_prev,i| <= max_rate·T, counts the inputs it clipped, and with
    /// [`LimitFeed::Limited`] re-integrates the tick from its start with the observer and the
    /// adaptation fed the limited v (as [`Controller::step_applied`] does), so that x̂ follows the
    /// command the plant really gets. `self.backup` holds the state at t_k.
    fn limit(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), StepError> {
        let mut clipped = false;
        for (i, l) in self.params.actuator.iter().enumerate() {
            let mut x = v[i];
            if let (Some(r), true) = (l.max_rate, self.has_prev) {
                let d = r * self.period;
                x = x.clamp(self.v_prev[i] - d, self.v_prev[i] + d);
            }
            if let Some(m) = l.max_abs {
                x = x.clamp(-m, m);
            }
            if x != v[i] {
                self.limited[i] += 1;
                clipped = true;
            }
            self.v_lim[i] = x;
        }
        if clipped && self.params.limit_feed == LimitFeed::Limited {
            // Back to t_k; on an error step_applied leaves the state there, as step promises.
            self.s.copy_from_slice(&self.backup);
            let v_lim = std::mem::take(&mut self.v_lim);
            let r = self.step_applied(t_k, y, &v_lim, false);
            self.v_lim = v_lim;
            r?;
        }
        v.copy_from_slice(&self.v_lim);
        self.v_prev.copy_from_slice(v);
        self.has_prev = true;
        Ok(())
    }

    /// Ticks on which each input's actuator limit clipped the command.
    pub fn limited_ticks(&self) -> &[u64] {
        &self.limited
    }

    /// One tick the controller did not answer (a gap, [`crate::gap`]): integrates its ODE over
    /// [t, t + T] with y held at `y` and each observer's x̂'_{i,m} fed `v_applied`, the command the
    /// plant really applied over that tick (21), instead of the law's own v. Adaptation is frozen
    /// over the tick if `freeze` (the plant was in its safe state) or if the controller is frozen.
    /// With v given, the stiff loop through v is open, so classical RK4 in [`Controller::substeps`]
    /// substeps is used. On error nothing changes (the state is rolled back).
    pub fn step_applied(
        &mut self,
        t: f64,
        y: &[f64],
        v_applied: &[f64],
        freeze: bool,
    ) -> Result<(), StepError> {
        self.check_input(t, y, v_applied.len())?;
        if let Some(i) = v_applied.iter().position(|x| !x.is_finite()) {
            return Err(StepError::BadInput {
                t,
                what: format!("applied v[{}] = {} is not finite", i + 1, v_applied[i]),
            });
        }
        self.backup.copy_from_slice(&self.s);
        let frozen = self.frozen || freeze;
        let h = self.h;
        for k in 0..self.substeps {
            let ts = t + k as f64 * h;
            discretize::applied_rk4_substep(
                &self.params,
                &mut self.ws,
                frozen,
                ts,
                h,
                y,
                v_applied,
                &mut self.s,
            );
            if let Some(idx) = self.s.iter().position(|x| !x.is_finite()) {
                let what = format!("{} = {}", self.params.state_name(idx), self.s[idx]);
                self.s.copy_from_slice(&self.backup);
                return Err(StepError::NonFinite { t: ts + h, what });
            }
        }
        Ok(())
    }

    /// Re-entry after the plant's safe state (issue 20, `loop.reentry = "align"`): re-initialises
    /// the unmeasured estimates so that the backstepping errors vanish, χ_{i,j} = 0 for j >= 2
    /// (34), by x̂_{i,j+1} := α_{i,j}(t, y, state) in order j = 1 .. m_i - 1 (each α_{i,j} reads
    /// the x̂_{i,1..j} just set). θ and ε̂ are kept. The next [`Controller::step`] then runs the
    /// ordinary law from there. On error nothing changes.
    pub fn align(&mut self, t: f64, y: &[f64]) -> Result<(), StepError> {
        if y.len() != self.n() || !t.is_finite() || y.iter().any(|x| !x.is_finite()) {
            return Err(StepError::BadInput {
                t,
                what: "align needs a finite t and n finite outputs".into(),
            });
        }
        self.backup.copy_from_slice(&self.s);
        for (i, sp) in self.params.subsystems.iter().enumerate() {
            let law = crate::law::Law {
                sub: sp,
                frozen: self.frozen,
            };
            let mut yr = [0.0; crate::MAX_ORDER + 1];
            self.params.reference.outputs[i].derivatives(t, &mut yr);
            for j in 1..sp.order {
                let w = law.vars_from_state(y[i], &yr, &self.s);
                let Some(a) = law.alpha(j, &w) else { break };
                let idx = sp.xhat_off + j;
                if !a.is_finite() {
                    self.s.copy_from_slice(&self.backup);
                    return Err(StepError::NonFinite {
                        t,
                        what: format!("alpha[{},{j}] = {a}", i + 1),
                    });
                }
                self.s[idx] = a;
            }
        }
        Ok(())
    }

    /// x̂ flattened subsystem-major: x̂_{1,1}..x̂_{1,m1}, x̂_{2,1}, ...
    pub fn xhat(&self) -> &[f64] {
        &self.s[..self.params.n_xhat]
    }

    /// y_{i,r}(t) into `yr` (at most n entries are written).
    pub fn reference(&self, t: f64, yr: &mut [f64]) {
        for (o, r) in yr.iter_mut().zip(self.params.reference.outputs.iter()) {
            *o = r.value(t);
        }
    }

    /// The whole controller state (x̂, θ, ε̂) in the layout of `params.rs`, for bound checks.
    pub fn state(&self) -> &[f64] {
        &self.s
    }

    /// Back to the initial state (x̂0, θ0, ε̂0). Does not change the frozen flag.
    pub fn reset(&mut self) {
        self.s.copy_from_slice(&self.s0);
        self.has_prev = false;
        self.set_widening(1.0);
        self.env.fill(0.0);
        self.env_head = 0;
        self.env_fill = 0;
        self.bound_left = 0;
    }

    /// x̂ <- x̂0 only (a new plant appeared); θ and ε̂ keep what they learnt.
    pub fn reset_observer(&mut self) {
        let n = self.params.n_xhat;
        self.s[..n].copy_from_slice(&self.s0[..n]);
    }

    /// Freezes (θ' = ε̂' = 0) or resumes the adaptation (peer lost).
    pub fn set_adaptation_frozen(&mut self, frozen: bool) {
        self.frozen = frozen;
    }

    /// Rosenbrock only: also linearize in time (t as an extra state: the `h² ∂f/∂t` and `h ∂v/∂t`
    /// terms). Off by default; see `discretize.rs` for why (it loses Example 2 at 1 ms with one
    /// substep). For experiments and the test that documents that choice.
    pub fn set_rosenbrock_time_term(&mut self, on: bool) {
        self.ws.time_term = on;
    }

    /// Whether the adaptation is frozen.
    pub fn adaptation_frozen(&self) -> bool {
        self.frozen
    }

    /// The command the law gives at (t, y, current state), without advancing anything, with G_i:
    /// writes v_i(t) into `v` and G_i into `g`. For diagnostics and tests; does not allocate.
    pub fn law_command(&mut self, t: f64, y: &[f64], v: &mut [f64], g: &mut [f64]) {
        discretize::eval_f64(
            &self.params,
            self.frozen,
            t,
            y,
            &self.s,
            &mut self.ws.ds,
            &mut self.ws.v,
            &mut self.ws.g,
        );
        for (o, x) in v.iter_mut().zip(self.ws.v.iter()) {
            *o = *x;
        }
        for (o, x) in g.iter_mut().zip(self.ws.g.iter()) {
            *o = *x;
        }
    }

    /// The controller ODE's right-hand side ċ = f(t, c; y) at the current state, into `dc`
    /// (length = `state().len()`). For tests and diagnostics.
    pub fn derivative(&mut self, t: f64, y: &[f64], dc: &mut [f64]) {
        discretize::eval_f64(
            &self.params,
            self.frozen,
            t,
            y,
            &self.s,
            &mut self.ws.ds,
            &mut self.ws.v,
            &mut self.ws.g,
        );
        for (o, x) in dc.iter_mut().zip(self.ws.ds.iter()) {
            *o = *x;
        }
    }

    /// Sets the whole state (same layout as [`Controller::state`]); for tests and for restoring a
    /// snapshot. Refuses a wrong length or non-finite values.
    pub fn set_state(&mut self, c: &[f64]) -> Result<(), StepError> {
        if c.len() != self.s.len() || c.iter().any(|x| !x.is_finite()) {
            return Err(StepError::BadInput {
                t: f64::NAN,
                what: format!(
                    "a state needs {} finite values, got {}",
                    self.s.len(),
                    c.len()
                ),
            });
        }
        self.s.copy_from_slice(c);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::tests::example_params;
    use crate::params::ActuatorLimit;

    const T: f64 = 1e-3;

    /// Example 1 after 200 ticks of a synthetic y, with the given limits.
    fn warmed(limits: Vec<ActuatorLimit>, feed: LimitFeed) -> Controller {
        let p = example_params(1).with_actuator(limits, feed).unwrap();
        let mut c = Controller::new(&p, T).unwrap();
        let mut v = [0.0; 2];
        for k in 0..200 {
            let t = k as f64 * T;
            c.step(t, &[t.sin() + 0.05, t.sin() - 0.05], &mut v)
                .unwrap();
        }
        c
    }

    /// The unit test: on a clipped tick the observer and the adaptation integrate the
    /// command chosen by `actuator_feed`: the limited one (the tick re-integrated with it, as a
    /// gap tick is), or the law's own (the state of the unlimited step).
    #[test]
    fn a_clipped_tick_feeds_the_observer_the_chosen_command() {
        let tight = vec![
            ActuatorLimit {
                max_abs: Some(0.01),
                max_rate: None,
            };
            2
        ];
        let (t, y) = (0.2, [0.7, -0.4]);
        let mut free = warmed(Vec::new(), LimitFeed::Limited);
        let mut v_free = [0.0; 2];
        let start = free.state().to_vec();
        free.step(t, &y, &mut v_free).unwrap();
        assert!(
            v_free.iter().all(|v| v.abs() > 0.01),
            "the test needs a clipped tick: {v_free:?}"
        );

        for feed in [LimitFeed::Limited, LimitFeed::Law] {
            let mut c = warmed(tight.clone(), feed);
            c.set_state(&start).unwrap();
            let before = c.limited_ticks().to_vec();
            let mut v = [0.0; 2];
            c.step(t, &y, &mut v).unwrap();
            assert_eq!(
                v,
                [0.01f64.copysign(v_free[0]), 0.01f64.copysign(v_free[1])]
            );
            assert_eq!(c.limited_ticks()[0], before[0] + 1);
            let expected = match feed {
                LimitFeed::Law => free.state().to_vec(),
                LimitFeed::Limited => {
                    let mut r = warmed(Vec::new(), LimitFeed::Limited);
                    r.set_state(&start).unwrap();
                    r.step_applied(t, &y, &v, false).unwrap();
                    r.state().to_vec()
                }
            };
            assert_eq!(c.state(), &expected[..], "{feed:?}");
        }
    }

    #[test]
    fn the_rate_limit_bounds_each_change_and_bad_limits_are_refused() {
        let rate = vec![
            ActuatorLimit {
                max_abs: None,
                max_rate: Some(50.0),
            };
            2
        ];
        let mut c = warmed(rate, LimitFeed::Limited);
        let (mut prev, mut v) = ([0.0; 2], [0.0; 2]);
        c.step(0.2, &[0.0, 0.0], &mut prev).unwrap();
        for k in 1..50 {
            let t = 0.2 + k as f64 * T;
            // A jump in y asks for a jump in v; the limit lets it move 50/s · 1 ms per tick.
            c.step(t, &[1.0, -1.0], &mut v).unwrap();
            for i in 0..2 {
                assert!(
                    (v[i] - prev[i]).abs() <= 0.05 + 1e-12,
                    "tick {k}: {v:?} after {prev:?}"
                );
            }
            prev = v;
        }
        assert!(c.limited_ticks().iter().all(|&n| n > 0));

        let p = example_params(1);
        let bad =
            |l: ActuatorLimit, n: usize| p.clone().with_actuator(vec![l; n], LimitFeed::Limited);
        let e = bad(
            ActuatorLimit {
                max_abs: Some(-1.0),
                max_rate: None,
            },
            2,
        )
        .unwrap_err();
        assert_eq!(e.field(), "actuator[0].max_abs");
        let e = bad(
            ActuatorLimit {
                max_abs: None,
                max_rate: Some(f64::NAN),
            },
            2,
        )
        .unwrap_err();
        assert_eq!(e.field(), "actuator[0].max_rate");
        let e = bad(
            ActuatorLimit {
                max_abs: Some(1.0),
                max_rate: None,
            },
            3,
        )
        .unwrap_err();
        assert_eq!(e.field(), "actuator");
    }
}
