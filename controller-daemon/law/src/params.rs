//! Validated controller parameters, and where each quantity sits in the flat controller state.
//!
//! [`ControllerParams`] is built from plain numbers in three steps, each of which checks what it is
//! given and refuses with a [`ParamError`] naming the argument: [`StepFls::new`] (one FLS and its
//! adaptation gains), [`SubsystemParams::new`] (a [`SubsystemDesign`]: order, gains, initial state,
//! its steps' FLSs) and [`ControllerParams::new`] (the subsystems together, the reference, the
//! method). Once built, the law may rely on it (orders 2..=MAX_ORDER, dimensions consistent, FLS
//! inputs of steps j < m_i inside x̂̄_{i,j}, observer gains Hurwitz). From a config file,
//! `fuzzloop_controller::config::build_params` checks every value first with the TOML field names
//! and then calls these.
//!
//! The state vector (what [`crate::Controller::state`] returns) is laid out as
//!
//! ```text
//! [ x̂_{1,1} .. x̂_{1,m1}, x̂_{2,1} .. x̂_{n,mn},           all observer states, subsystem-major (21)
//!   θ_{1,j} for each step j of subsystem 1 with an FLS, then subsystem 2, ..   (43, 56/63, 70)
//!   ε̂_1 .. ε̂_n ]                                                           (44)
//! ```

use crate::fls::Fls;
use crate::reference::Reference;
use crate::{ParamError, finite, non_negative, positive};
use std::fmt;

/// The largest subsystem order m_i the law supports. The nesting depth of the dual numbers in the
/// backstepping chain is a type, so the order needs a compile-time cap (spec §4, trap 2).
pub const MAX_ORDER: usize = 4;

/// The largest total number of θ entries (rules) over the FLSs of steps j < m_i of one subsystem:
/// these are differentiated by the chain and carried in fixed-size arrays of nested duals. The FLS
/// of the last step m_i is never differentiated and has no such cap.
pub const MAX_DIFF_THETA: usize = 32;

/// How the controller's ODE is advanced over one tick (spec §8; see `discretize.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Semi-implicit Euler with frozen G (spec §8, method 1). Default when every m_i = 2.
    SemiImplicit,
    /// Linearly-implicit (Rosenbrock) Euler with the exact Jacobian (spec §8, method 2).
    Rosenbrock,
}

impl Method {
    /// The method's name as written in configs and reports: `semi-implicit` or `rosenbrock`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::SemiImplicit => "semi-implicit",
            Method::Rosenbrock => "rosenbrock",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The FLS of one backstepping step j of subsystem i (f̂_{i,j} = θ_{i,j}ᵀ φ_{i,j}).
#[derive(Debug, Clone)]
pub struct StepFls {
    pub(crate) fls: Fls,
    /// (subsystem, state), 0-based, one per FLS input.
    pub(crate) inputs: Vec<(usize, usize)>,
    /// For j < m_i: the own-subsystem state index of each input (inputs are inside x̂̄_{i,j}).
    pub(crate) local: Vec<usize>,
    /// The index of each input in the flat x̂ vector.
    pub(crate) global: Vec<usize>,
    /// γ_{i,j} (43, 56/63, 70).
    pub(crate) gamma: f64,
    /// σ_{i,j} (43, 56/63, 70).
    pub(crate) sigma: f64,
    /// θ_{i,j}(0).
    pub(crate) theta0: Vec<f64>,
    /// For j < m_i: offset of θ_{i,j} inside the law's per-subsystem `Vars::theta`.
    pub(crate) theta_local: usize,
    /// Offset of θ_{i,j} in the state vector.
    pub(crate) theta_global: usize,
}

impl StepFls {
    /// The FLS of one step: its rule base, its inputs as 0-based (subsystem, state) pairs (one per
    /// FLS input, no repeats), γ_{i,j}, σ_{i,j} > 0 and θ_{i,j}(0) (one finite value per rule).
    /// Whether the inputs exist, and whether a step j < m_i reads only x̂̄_{i,j}, is checked by
    /// [`ControllerParams::new`], which knows the subsystems. Errors name `inputs`, `gamma`, `sigma`
    /// or `theta0`.
    pub fn new(
        fls: Fls,
        inputs: Vec<(usize, usize)>,
        gamma: f64,
        sigma: f64,
        theta0: Vec<f64>,
    ) -> Result<Self, ParamError> {
        if inputs.len() != fls.n_inputs() {
            return Err(ParamError::new(
                "inputs",
                format!(
                    "{} (subsystem, state) pairs for an FLS of {} inputs",
                    inputs.len(),
                    fls.n_inputs()
                ),
            ));
        }
        for (q, &(si, xi)) in inputs.iter().enumerate() {
            if inputs[..q].contains(&(si, xi)) {
                return Err(ParamError::new(
                    format!("inputs[{q}]"),
                    format!(
                        "x̂_{{{},{}}} is already an input of this FLS",
                        si + 1,
                        xi + 1
                    ),
                ));
            }
        }
        let gamma = positive("gamma", gamma)?;
        let sigma = positive("sigma", sigma)?;
        let n_rules = fls.n_rules();
        if theta0.len() != n_rules {
            return Err(ParamError::new(
                "theta0",
                format!(
                    "needs {n_rules} values (one per rule), got {}",
                    theta0.len()
                ),
            ));
        }
        for (l, x) in theta0.iter().enumerate() {
            finite(&format!("theta0[{l}]"), *x)?;
        }
        Ok(StepFls {
            fls,
            inputs,
            local: Vec::new(),
            global: Vec::new(),
            gamma,
            sigma,
            theta0,
            theta_local: 0,
            theta_global: 0,
        })
    }

    /// The rule base.
    pub fn fls(&self) -> &Fls {
        &self.fls
    }
    /// The inputs as (subsystem, state) pairs, 0-based.
    pub fn inputs(&self) -> &[(usize, usize)] {
        &self.inputs
    }
    /// γ_{i,j}.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }
    /// σ_{i,j}.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    /// θ_{i,j}(0).
    pub fn theta0(&self) -> &[f64] {
        &self.theta0
    }
    /// Offset of θ_{i,j} in the controller state vector.
    pub fn theta_offset(&self) -> usize {
        self.theta_global
    }
}

/// One subsystem's design as plain numbers, before it is checked: what [`SubsystemParams::new`]
/// takes.
#[derive(Debug, Clone)]
pub struct SubsystemDesign {
    /// m_i, 2..=[`MAX_ORDER`].
    pub order: usize,
    /// Observer gains k_{i,1..m} (21), m values > 0; s^m + k1 s^(m-1) + .. + km must be Hurwitz.
    pub k: Vec<f64>,
    /// Design gains c_{i,1..m} (42, 47/59, 69), m values > 0.
    pub c: Vec<f64>,
    /// γ̄_i (44), > 0.
    pub gamma_bar: f64,
    /// σ̄_i (44), > 0.
    pub sigma_bar: f64,
    /// ς_i (42), the tanh smoothing width, > 0.
    pub varsigma: f64,
    /// τ_i (59), > 0.
    pub tau: f64,
    /// x̂_i(0), m finite values.
    pub xhat0: Vec<f64>,
    /// ε̂_i(0), >= 0.
    pub eps_hat0: f64,
    /// `steps[j-1]` is the FLS of step j, if the step has one (m entries); a step without one has
    /// no f̂ and no θ.
    pub steps: Vec<Option<StepFls>>,
}

/// One subsystem's design: order, gains, FLSs and initial state.
#[derive(Debug, Clone)]
pub struct SubsystemParams {
    pub(crate) order: usize,
    /// Observer gains k_{i,1..m} (21); unused entries are 0.
    pub(crate) k: [f64; MAX_ORDER],
    /// Design gains c_{i,1..m} (42, 47/59, 69); unused entries are 0.
    pub(crate) c: [f64; MAX_ORDER],
    pub(crate) gamma_bar: f64,
    pub(crate) sigma_bar: f64,
    pub(crate) varsigma: f64,
    pub(crate) tau: f64,
    pub(crate) xhat0: Vec<f64>,
    pub(crate) eps_hat0: f64,
    /// `steps[j-1]` is the FLS of step j, if any; `len() == order`.
    pub(crate) steps: Vec<Option<StepFls>>,
    /// Offset of x̂_{i,1} in the state vector.
    pub(crate) xhat_off: usize,
    /// Offset of ε̂_i in the state vector.
    pub(crate) eps_off: usize,
}

impl SubsystemParams {
    /// Checks a subsystem's design: the order, the lengths and signs of every gain, the Routh–Hurwitz
    /// condition on k, finite x̂_i(0), ε̂_i(0) >= 0, one `steps` entry per step, and at most
    /// [`MAX_DIFF_THETA`] rules over the FLSs of steps j < m_i. Errors name the [`SubsystemDesign`]
    /// field (`order`, `k[1]`, `tau`, `steps`).
    pub fn new(d: SubsystemDesign) -> Result<Self, ParamError> {
        let m = d.order;
        if !(2..=MAX_ORDER).contains(&m) {
            return Err(ParamError::new(
                "order",
                format!(
                    "must be 2..={MAX_ORDER}, got {m} (the design needs m_i >= 2; the dual-number nesting is capped at {MAX_ORDER})"
                ),
            ));
        }
        let k = gains("k", &d.k, m)?;
        if let Some(why) = hurwitz_failure(&k[..m]) {
            return Err(ParamError::new(
                "k",
                format!(
                    "observer gains are not Hurwitz (s^{m} + k1 s^{} + .. + k{m} must have all roots in the left half-plane): {why}",
                    m - 1
                ),
            ));
        }
        let c = gains("c", &d.c, m)?;
        let gamma_bar = positive("gamma_bar", d.gamma_bar)?;
        let sigma_bar = positive("sigma_bar", d.sigma_bar)?;
        let varsigma = positive("varsigma", d.varsigma)?;
        let tau = positive("tau", d.tau)?;
        if d.xhat0.len() != m {
            return Err(ParamError::new(
                "xhat0",
                format!("needs {m} values (order = {m}), got {}", d.xhat0.len()),
            ));
        }
        for (q, x) in d.xhat0.iter().enumerate() {
            finite(&format!("xhat0[{q}]"), *x)?;
        }
        let eps_hat0 = non_negative("eps_hat0", d.eps_hat0)?;
        if d.steps.len() != m {
            return Err(ParamError::new(
                "steps",
                format!(
                    "needs {m} entries (one per step, order = {m}), got {}",
                    d.steps.len()
                ),
            ));
        }
        let diff_theta: usize = d.steps[..m - 1]
            .iter()
            .flatten()
            .map(|st| st.fls.n_rules())
            .sum();
        if diff_theta > MAX_DIFF_THETA {
            return Err(ParamError::new(
                "steps",
                format!(
                    "the FLSs of steps j < m_i of one subsystem may have at most {MAX_DIFF_THETA} rules in all (they are differentiated in fixed-size arrays); got {diff_theta}"
                ),
            ));
        }
        Ok(SubsystemParams {
            order: m,
            k,
            c,
            gamma_bar,
            sigma_bar,
            varsigma,
            tau,
            xhat0: d.xhat0,
            eps_hat0,
            steps: d.steps,
            xhat_off: 0,
            eps_off: 0,
        })
    }

    /// m_i.
    pub fn order(&self) -> usize {
        self.order
    }
    /// k_{i,1..m} (21).
    pub fn k(&self) -> &[f64] {
        &self.k[..self.order]
    }
    /// c_{i,1..m} (42, 59).
    pub fn c(&self) -> &[f64] {
        &self.c[..self.order]
    }
    /// γ̄_i (44).
    pub fn gamma_bar(&self) -> f64 {
        self.gamma_bar
    }
    /// σ̄_i (44).
    pub fn sigma_bar(&self) -> f64 {
        self.sigma_bar
    }
    /// ς_i (42).
    pub fn varsigma(&self) -> f64 {
        self.varsigma
    }
    /// τ_i (59).
    pub fn tau(&self) -> f64 {
        self.tau
    }
    /// x̂_i(0).
    pub fn xhat0(&self) -> &[f64] {
        &self.xhat0
    }
    /// ε̂_i(0).
    pub fn eps_hat0(&self) -> f64 {
        self.eps_hat0
    }
    /// The FLS of step j (1-based), if the step has one.
    pub fn step_fls(&self, j: usize) -> Option<&StepFls> {
        j.checked_sub(1)
            .and_then(|i| self.steps.get(i))
            .and_then(|s| s.as_ref())
    }
    /// Offset of x̂_{i,1} in the state vector.
    pub fn xhat_offset(&self) -> usize {
        self.xhat_off
    }
    /// Offset of ε̂_i in the state vector.
    pub fn eps_offset(&self) -> usize {
        self.eps_off
    }
}

/// An actuator's limits on one input (issue 19): the command sent is clamped to |v| <= `max_abs`
/// and to a change of at most `max_rate`·T per tick. Absent: no limit of that kind.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorLimit {
    /// The largest |v|.
    pub max_abs: Option<f64>,
    /// The largest |dv/dt|, per second.
    pub max_rate: Option<f64>,
}

/// Which command the observer (21) and the adaptive laws integrate on a tick the actuator limit
/// clipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LimitFeed {
    /// The limited v, the value actually sent (the usual anti-windup choice): the tick is
    /// re-integrated with it, as a gap tick is (`Controller::step_applied`).
    #[default]
    Limited,
    /// The law's own v, as if there were no limit.
    Law,
}

/// Everything the controller needs, validated (see [`ControllerParams::new`]).
#[derive(Debug, Clone)]
pub struct ControllerParams {
    pub(crate) subsystems: Vec<SubsystemParams>,
    pub(crate) reference: Reference,
    pub(crate) method: Method,
    pub(crate) substeps: usize,
    pub(crate) n_xhat: usize,
    pub(crate) n_state: usize,
    /// One per input, or empty (no limit, the paper's case).
    pub(crate) actuator: Vec<ActuatorLimit>,
    pub(crate) limit_feed: LimitFeed,
}

impl ControllerParams {
    /// The whole controller: the subsystems in output order, one reference per subsystem (every
    /// number finite), the method and the integration substeps per tick (>= 1). Checks what the
    /// subsystems could not check alone: every FLS input names an existing (subsystem, state), and
    /// the FLS of a step j < m_i reads only x̂_{i,1..j} (spec §2: H differentiates along exactly
    /// those). Errors name `subsystems[i].steps[j-1].inputs[q]`, `reference.outputs[i]...` or
    /// `substeps` (0-based indices).
    pub fn new(
        subsystems: Vec<SubsystemParams>,
        reference: Reference,
        method: Method,
        substeps: usize,
    ) -> Result<Self, ParamError> {
        let n = subsystems.len();
        if n == 0 {
            return Err(ParamError::new(
                "subsystems",
                "needs at least one subsystem",
            ));
        }
        for (i, s) in subsystems.iter().enumerate() {
            for (jm1, st) in s.steps.iter().enumerate() {
                let Some(st) = st else { continue };
                let j = jm1 + 1;
                for (q, &(si, xi)) in st.inputs.iter().enumerate() {
                    let field = format!("subsystems[{i}].steps[{jm1}].inputs[{q}]");
                    if si >= n || xi >= subsystems[si].order {
                        return Err(ParamError::new(
                            field,
                            format!(
                                "(subsystem, state) = ({si}, {xi}) (0-based) does not exist: there are {n} subsystems{}",
                                if si < n {
                                    format!(
                                        " and subsystem {si} has order {}",
                                        subsystems[si].order
                                    )
                                } else {
                                    String::new()
                                }
                            ),
                        ));
                    }
                    if j < s.order && (si != i || xi >= j) {
                        return Err(ParamError::new(
                            field,
                            format!(
                                "the FLS of step {j} < m_i = {} may take only x̂_{{{},1..{j}}} (spec §2: H differentiates along exactly those), got x̂_{{{},{}}}",
                                s.order,
                                i + 1,
                                si + 1,
                                xi + 1
                            ),
                        ));
                    }
                }
            }
        }
        if reference.outputs.len() != n {
            return Err(ParamError::new(
                "reference.outputs",
                format!(
                    "needs one output per subsystem ({n}), got {}",
                    reference.outputs.len()
                ),
            ));
        }
        for (i, o) in reference.outputs.iter().enumerate() {
            let p = format!("reference.outputs[{i}]");
            finite(&format!("{p}.offset"), o.offset)?;
            for (q, s) in o.sines.iter().enumerate() {
                let sp = format!("{p}.sines[{q}]");
                finite(&format!("{sp}.amplitude"), s.amplitude)?;
                finite(&format!("{sp}.omega"), s.omega)?;
                finite(&format!("{sp}.phase"), s.phase)?;
            }
        }
        if substeps == 0 {
            return Err(ParamError::new("substeps", "must be >= 1, got 0"));
        }
        Ok(Self::assemble(subsystems, reference, method, substeps))
    }

    /// Lays out the state vector and fills in every offset, on pieces [`ControllerParams::new`] has
    /// checked.
    fn assemble(
        mut subsystems: Vec<SubsystemParams>,
        reference: Reference,
        method: Method,
        substeps: usize,
    ) -> Self {
        let mut xoffs = Vec::with_capacity(subsystems.len());
        let mut off = 0;
        for s in &subsystems {
            xoffs.push(off);
            off += s.order;
        }
        let n_xhat = off;
        for (i, s) in subsystems.iter_mut().enumerate() {
            s.xhat_off = xoffs[i];
            let order = s.order;
            let mut local = 0;
            for (jm1, st) in s.steps.iter_mut().enumerate() {
                if let Some(st) = st {
                    st.global = st.inputs.iter().map(|&(si, q)| xoffs[si] + q).collect();
                    st.local = st.inputs.iter().map(|&(_, q)| q).collect();
                    st.theta_global = off;
                    off += st.fls.n_rules();
                    if jm1 + 1 < order {
                        st.theta_local = local;
                        local += st.fls.n_rules();
                    }
                }
            }
        }
        for s in subsystems.iter_mut() {
            s.eps_off = off;
            off += 1;
        }
        ControllerParams {
            subsystems,
            reference,
            method,
            substeps,
            n_xhat,
            n_state: off,
            actuator: Vec::new(),
            limit_feed: LimitFeed::Limited,
        }
    }

    /// The same parameters with actuator limits, one per input (`limits` empty: none), and the
    /// command their ticks feed the observer. Refuses a count other than n and a limit that is
    /// not finite and > 0 (errors name `actuator[i].max_abs` / `.max_rate`).
    pub fn with_actuator(
        mut self,
        limits: Vec<ActuatorLimit>,
        feed: LimitFeed,
    ) -> Result<Self, ParamError> {
        if !limits.is_empty() && limits.len() != self.subsystems.len() {
            return Err(ParamError::new(
                "actuator",
                format!(
                    "needs one entry per input ({}), got {}",
                    self.subsystems.len(),
                    limits.len()
                ),
            ));
        }
        for (i, l) in limits.iter().enumerate() {
            if let Some(x) = l.max_abs {
                crate::positive(&format!("actuator[{i}].max_abs"), x)?;
            }
            if let Some(x) = l.max_rate {
                crate::positive(&format!("actuator[{i}].max_rate"), x)?;
            }
        }
        self.actuator = if limits.iter().all(|l| *l == ActuatorLimit::default()) {
            Vec::new()
        } else {
            limits
        };
        self.limit_feed = feed;
        Ok(self)
    }

    /// The actuator limits, one per input, or empty.
    pub fn actuator(&self) -> &[ActuatorLimit] {
        &self.actuator
    }

    /// What a limited tick feeds the observer.
    pub fn limit_feed(&self) -> LimitFeed {
        self.limit_feed
    }

    /// The subsystems, in order.
    pub fn subsystems(&self) -> &[SubsystemParams] {
        &self.subsystems
    }
    /// The reference signals, one per subsystem.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }
    /// The discretization ("auto" already resolved).
    pub fn method(&self) -> Method {
        self.method
    }
    /// Integration substeps per tick.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
    /// The number of observer states Σ m_i.
    pub fn n_xhat(&self) -> usize {
        self.n_xhat
    }
    /// The length of the controller state vector (x̂, θ, ε̂).
    pub fn n_state(&self) -> usize {
        self.n_state
    }
    /// The initial controller state (x̂0, θ0, ε̂0) in the layout of the module docs.
    pub fn initial_state(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.n_state];
        for sp in &self.subsystems {
            s[sp.xhat_off..sp.xhat_off + sp.order].copy_from_slice(&sp.xhat0);
            for st in sp.steps.iter().flatten() {
                s[st.theta_global..st.theta_global + st.theta0.len()].copy_from_slice(&st.theta0);
            }
            s[sp.eps_off] = sp.eps_hat0;
        }
        s
    }
    /// A readable name for state index `idx` (`xhat[1,2]`, `theta[2,1][4]`, `eps_hat[1]`, 1-based).
    pub fn state_name(&self, idx: usize) -> String {
        for (i, sp) in self.subsystems.iter().enumerate() {
            if (sp.xhat_off..sp.xhat_off + sp.order).contains(&idx) {
                return format!("xhat[{},{}]", i + 1, idx - sp.xhat_off + 1);
            }
            if idx == sp.eps_off {
                return format!("eps_hat[{}]", i + 1);
            }
            for (jm1, st) in sp.steps.iter().enumerate() {
                if let Some(st) = st
                    && (st.theta_global..st.theta_global + st.fls.n_rules()).contains(&idx)
                {
                    return format!(
                        "theta[{},{}][{}]",
                        i + 1,
                        jm1 + 1,
                        idx - st.theta_global + 1
                    );
                }
            }
        }
        format!("state[{idx}]")
    }
}

/// k_{i,1..m} or c_{i,1..m}: m values, each finite and > 0; unused entries are 0.
fn gains(field: &str, v: &[f64], m: usize) -> Result<[f64; MAX_ORDER], ParamError> {
    if v.len() != m {
        return Err(ParamError::new(
            field,
            format!(
                "needs {m} values (one per state, order = {m}), got {}",
                v.len()
            ),
        ));
    }
    let mut out = [0.0; MAX_ORDER];
    for (q, x) in v.iter().enumerate() {
        out[q] = positive(&format!("{field}[{q}]"), *x)?;
    }
    Ok(out)
}

/// Routh–Hurwitz for the observer polynomial s^m + k1 s^(m-1) + .. + km, m = 2..=4, with every k > 0
/// already checked: `None` when all its roots are in the open left half-plane, otherwise which
/// inequality fails (`needs k1·k2 > k3, got 1 <= 1`).
pub fn hurwitz_failure(k: &[f64]) -> Option<String> {
    match k.len() {
        2 => None,
        3 => {
            let (k1, k2, k3) = (k[0], k[1], k[2]);
            (k1 * k2 <= k3).then(|| format!("needs k1·k2 > k3, got {} <= {k3}", k1 * k2))
        }
        4 => {
            let (k1, k2, k3, k4) = (k[0], k[1], k[2], k[3]);
            let lhs = k1 * k2 * k3;
            let rhs = k3 * k3 + k1 * k1 * k4;
            if k1 * k2 <= k3 {
                Some(format!("needs k1·k2 > k3, got {} <= {k3}", k1 * k2))
            } else if lhs <= rhs {
                Some(format!("needs k1·k2·k3 > k3² + k1²·k4, got {lhs} <= {rhs}"))
            } else {
                None
            }
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::RefSignal;

    fn one_rule(n_in: usize) -> Fls {
        Fls::new(n_in, vec![0.0; n_in], vec![1.0; n_in]).unwrap()
    }

    fn design(steps: Vec<Option<StepFls>>) -> SubsystemDesign {
        SubsystemDesign {
            order: 2,
            k: vec![3.0, 20.0],
            c: vec![4.0, 10.0],
            gamma_bar: 6.0,
            sigma_bar: 0.1,
            varsigma: 0.01,
            tau: 10.0,
            xhat0: vec![0.0, 0.0],
            eps_hat0: 0.0,
            steps,
        }
    }

    fn field<T: fmt::Debug>(r: Result<T, ParamError>) -> String {
        r.unwrap_err().field().to_string()
    }

    #[test]
    fn hurwitz_check_for_higher_orders() {
        assert!(hurwitz_failure(&[1.0, 1.0, 1.0]).is_some()); // k1 k2 = k3
        assert!(hurwitz_failure(&[6.0, 11.0, 6.0]).is_none()); // (s+1)(s+2)(s+3)
        assert!(hurwitz_failure(&[10.0, 35.0, 50.0, 24.0]).is_none()); // (s+1)(s+2)(s+3)(s+4)
        assert!(hurwitz_failure(&[1.0, 1.0, 0.5, 1.0]).is_some());
        // Against the companion matrix: s^3 + s^2 + 4 s + 30 has roots -3.6 and 1.3 ± 2.5i.
        assert!(hurwitz_failure(&[1.0, 4.0, 30.0]).is_some());
    }

    #[test]
    fn step_fls_refuses_naming_its_arguments() {
        let ok = StepFls::new(one_rule(1), vec![(0, 0)], 1.0, 1.0, vec![0.0]).unwrap();
        assert_eq!(ok.gamma(), 1.0);
        assert_eq!(
            field(StepFls::new(one_rule(2), vec![(0, 0)], 1.0, 1.0, vec![0.0])),
            "inputs"
        );
        assert_eq!(
            field(StepFls::new(
                one_rule(2),
                vec![(0, 0), (0, 0)],
                1.0,
                1.0,
                vec![0.0]
            )),
            "inputs[1]"
        );
        assert_eq!(
            field(StepFls::new(one_rule(1), vec![(0, 0)], 0.0, 1.0, vec![0.0])),
            "gamma"
        );
        assert_eq!(
            field(StepFls::new(
                one_rule(1),
                vec![(0, 0)],
                1.0,
                f64::NAN,
                vec![0.0]
            )),
            "sigma"
        );
        assert_eq!(
            field(StepFls::new(one_rule(1), vec![(0, 0)], 1.0, 1.0, vec![])),
            "theta0"
        );
        assert_eq!(
            field(StepFls::new(
                one_rule(1),
                vec![(0, 0)],
                1.0,
                1.0,
                vec![f64::INFINITY]
            )),
            "theta0[0]"
        );
    }

    #[test]
    fn subsystem_refuses_naming_the_design_field() {
        assert!(SubsystemParams::new(design(vec![None, None])).is_ok());
        let bad = |f: &dyn Fn(&mut SubsystemDesign)| {
            let mut d = design(vec![None, None]);
            f(&mut d);
            field(SubsystemParams::new(d))
        };
        assert_eq!(bad(&|d| d.order = 5), "order");
        assert_eq!(bad(&|d| d.k = vec![3.0]), "k");
        assert_eq!(bad(&|d| d.k[1] = -1.0), "k[1]");
        assert_eq!(
            bad(&|d| {
                d.order = 3;
                d.k = vec![1.0, 1.0, 1.0];
                d.c = vec![1.0; 3];
                d.xhat0 = vec![0.0; 3];
                d.steps = vec![None, None, None];
            }),
            "k"
        );
        assert_eq!(bad(&|d| d.c[0] = 0.0), "c[0]");
        assert_eq!(bad(&|d| d.gamma_bar = 0.0), "gamma_bar");
        assert_eq!(bad(&|d| d.sigma_bar = -1.0), "sigma_bar");
        assert_eq!(bad(&|d| d.varsigma = f64::NAN), "varsigma");
        assert_eq!(bad(&|d| d.tau = 0.0), "tau");
        assert_eq!(bad(&|d| d.xhat0 = vec![0.0]), "xhat0");
        assert_eq!(bad(&|d| d.xhat0[1] = f64::NAN), "xhat0[1]");
        assert_eq!(bad(&|d| d.eps_hat0 = -0.5), "eps_hat0");
        assert_eq!(bad(&|d| d.steps = vec![None]), "steps");
        let big = Fls::new(
            1,
            vec![0.0; MAX_DIFF_THETA + 1],
            vec![1.0; MAX_DIFF_THETA + 1],
        )
        .unwrap();
        let step1 =
            StepFls::new(big, vec![(0, 0)], 1.0, 1.0, vec![0.0; MAX_DIFF_THETA + 1]).unwrap();
        assert_eq!(
            field(SubsystemParams::new(design(vec![Some(step1), None]))),
            "steps"
        );
    }

    #[test]
    fn controller_params_check_inputs_reference_and_substeps() {
        let reference = |n: usize| Reference {
            outputs: vec![RefSignal::default(); n],
        };
        let sub = |steps| SubsystemParams::new(design(steps)).unwrap();
        let fls1 = |inputs: Vec<(usize, usize)>| {
            Some(StepFls::new(one_rule(inputs.len()), inputs, 1.0, 1.0, vec![0.0]).unwrap())
        };
        let new =
            |subs, r, substeps| ControllerParams::new(subs, r, Method::SemiImplicit, substeps);

        let p = new(
            vec![
                sub(vec![fls1(vec![(0, 0)]), fls1(vec![(0, 1), (1, 0)])]),
                sub(vec![None, None]),
            ],
            reference(2),
            1,
        )
        .unwrap();
        assert_eq!(p.n_xhat(), 4);
        assert_eq!(p.n_state(), 4 + 1 + 1 + 2);
        assert_eq!(p.initial_state().len(), p.n_state());

        assert_eq!(field(new(vec![], reference(0), 1)), "subsystems");
        // An input of a subsystem or a state that does not exist.
        assert_eq!(
            field(new(
                vec![sub(vec![None, fls1(vec![(1, 0)])])],
                reference(1),
                1
            )),
            "subsystems[0].steps[1].inputs[0]"
        );
        assert_eq!(
            field(new(
                vec![sub(vec![None, fls1(vec![(0, 0), (0, 2)])])],
                reference(1),
                1
            )),
            "subsystems[0].steps[1].inputs[1]"
        );
        // Step 1 < m_i may read only x̂_{i,1}.
        assert_eq!(
            field(new(
                vec![sub(vec![fls1(vec![(0, 1)]), None])],
                reference(1),
                1
            )),
            "subsystems[0].steps[0].inputs[0]"
        );
        assert_eq!(
            field(new(
                vec![sub(vec![fls1(vec![(1, 0)]), None]), sub(vec![None, None])],
                reference(2),
                1
            )),
            "subsystems[0].steps[0].inputs[0]"
        );
        assert_eq!(
            field(new(vec![sub(vec![None, None])], reference(2), 1)),
            "reference.outputs"
        );
        let mut r = reference(1);
        r.outputs[0].offset = f64::NAN;
        assert_eq!(
            field(new(vec![sub(vec![None, None])], r, 1)),
            "reference.outputs[0].offset"
        );
        assert_eq!(
            field(new(vec![sub(vec![None, None])], reference(1), 0)),
            "substeps"
        );
    }
}
