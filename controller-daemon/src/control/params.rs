//! Validated controller parameters, and where each quantity sits in the flat controller state.
//!
//! [`ControllerParams`] is built only by [`crate::config::build_params`], which checks every value
//! and names the offending TOML field; once built, the law may rely on it (orders 2..=MAX_ORDER,
//! dimensions consistent, FLS inputs of steps j < m_i inside x̂̄_{i,j}, observer gains Hurwitz).
//!
//! The state vector (what [`crate::control::Controller::state`] returns) is laid out as
//!
//! ```text
//! [ x̂_{1,1} .. x̂_{1,m1}, x̂_{2,1} .. x̂_{n,mn},           all observer states, subsystem-major (21)
//!   θ_{1,j} for each step j of subsystem 1 with an FLS, then subsystem 2, ..   (43, 56/63, 70)
//!   ε̂_1 .. ε̂_n ]                                                           (44)
//! ```

use super::fls::Fls;
use super::reference::Reference;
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

/// Everything the controller needs, validated (see [`crate::config::build_params`]).
#[derive(Debug, Clone)]
pub struct ControllerParams {
    pub(crate) subsystems: Vec<SubsystemParams>,
    pub(crate) reference: Reference,
    pub(crate) method: Method,
    pub(crate) substeps: usize,
    pub(crate) n_xhat: usize,
    pub(crate) n_state: usize,
}

impl ControllerParams {
    /// Lays out the state vector and fills in every offset. Only `config.rs` calls this, after it
    /// has validated the pieces.
    pub(crate) fn assemble(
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
        }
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
