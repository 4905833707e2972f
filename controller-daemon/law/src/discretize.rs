//! Running the continuous-time law at a fixed period (spec §8).
//!
//! # Why not the textbook update
//!
//! The law is stiff. In the last step the command carries the term `-G_i χ_{i,m}` with
//! `G_i = c_{i,m} + (3/2 + τ_i/2)(∂α_{i,m-1}/∂y_i)² + τ_i/2`, and ∂α_{i,1}/∂y_i reaches ε̂_i/ς_i. With
//! ς = 0.01, G reaches ~3e4 /s in Example 1 and ~2e6 /s in Example 2 (and ~1e9 for an m = 3 chain,
//! where ∂α_{i,2}/∂y contains ∂²α_{i,1}/∂y² ~ ε̂/ς²). The loop v → x̂_{i,m} → χ_{i,m} → v closes
//! *inside the controller*: `x̂'_{i,m} = base_i + v_i`, and v_i contains `-G_i x̂_{i,m}`. An explicit
//! Euler or RK4 update of (x̂, θ, ε̂) once per period therefore has a step h·G far beyond its
//! stability limit (~2) and diverges at every period from 0.1 ms up; explicit substepping needs
//! h < 2/G_max (20 substeps per ms for Example 1, ~2000 for Example 2).
//!
//! # What is done instead
//!
//! Over each tick [t_k, t_k + T] the controller integrates its own ODE `ċ = f(t, c; y_k)` (observer
//! (21) + adaptive laws (43, 44, 56/63, 70), with v given continuously by the law), y held at the
//! sample y_k, with a stiff-stable method, in N substeps of h = T/N. The command held over the tick
//! is the **average of v along that integration**, not v at the start of the tick: each new sample
//! changes χ_{i,1} by Δy and the start value carries the spike `G·(∂α/∂y)·Δy`, which makes the loop
//! diverge even with a stiff-stable integrator; the average is what the observer's x̂_{i,m} actually
//! integrated, so observer and plant see the same input.
//!
//! ## Method 1: semi-implicit Euler with frozen G ([`Method::SemiImplicit`], spec §8.1)
//!
//! One evaluation of the law per substep at (t, y_k, c) gives ċ, v_i and G_i. Then
//!
//! ```text
//! Δ_i = h ċ[x̂_{i,m}] / (1 + h G_i)         x̂_{i,m} += Δ_i      (backward Euler in the G χ_{i,m} direction)
//! every other state += h ċ                                          (explicit Euler)
//! v̄_i = v_i - G_i Δ_i                                               (= the backward-Euler end value of v)
//! ```
//!
//! and the held command is the mean of v̄ over the substeps. Since ċ[x̂_{i,m}] = base_i + v_i,
//! Δ_i = h (base_i + v̄_i): v̄ is exactly the average command that the x̂_{i,m} update used. This works
//! for m_i = 2 because the stiffness sits in that one term: the only large eigenvalue of the
//! controller Jacobian is ≈ -G_i on the x̂_{i,m} diagonal (∂x̂'_{i,m}/∂x̂_{i,m} = -G_i +
//! ∂α_{i,m-1}/∂x̂_{i,m-1}), and treating it implicitly is unconditionally stable, while everything
//! else evolves on the plant's time scale. For m_i > 2 further stiff directions can appear (second
//! derivatives of tanh(χ/ς), of order ε̂/ς²), so [`stiffness_figure`] measures it before the method
//! is allowed: at probe states it takes the AD Jacobian J and compares the linear amplification of
//! one frozen-G substep, ρ(I + h D J) with D dividing each x̂_{i,m} row by 1 + h G_i, with that of
//! the L-stable linearly-implicit step, ρ((I - h J)⁻¹). If the frozen-G step amplifies a mode that
//! the L-stable step damps, some stiffness sits outside G·χ_{i,m} and `Controller::new` refuses the
//! method (naming `controller.method` and giving both figures).
//!
//! The simpler figure "h·ρ(J with the -G_i diagonal entries removed) < 1" is reported too but is not
//! the criterion: removing -G_i leaves the coupling x̂_{i,m-1} ⇄ x̂_{i,m} (entries 1 and
//! G_i·∂α_{i,m-1}/∂x̂_{i,m-1}) with eigenvalues ±√(G_i·∂α/∂x̂), which the implicit x̂_{i,m} update
//! handles (its row is divided by 1 + h G_i). Measured at T = 1 ms: Examples 1 and 2 give 0.11 and
//! 0.10; Example 3 (m = 3, ς = 0.1) gives 160, yet the frozen-G scheme tracks it exactly like
//! Rosenbrock (tail max error 0.043 for both), and the amplification criterion passes
//! (ρ = 0.9995 for both steps). With ς = 0.01 in Example 3 the frozen-G scheme diverges in closed
//! loop (unbounded at t ≈ 4.4 s) while Rosenbrock tracks to 0.025; there the amplification
//! criterion fails (ρ(I + hDJ) up to ~5800 against ρ((I - hJ)⁻¹) <= 1.3).
//!
//! ## Method 2: linearly-implicit (Rosenbrock) Euler ([`Method::Rosenbrock`], spec §8.2)
//!
//! With the exact Jacobian J = ∂f/∂c (one `Dual64` direction per column, through the same generic
//! law), per substep from (t, c)
//!
//! ```text
//! (I - h J) Δ = h f(t, c)           c += Δ
//! v̄ = v + (∂v/∂c) Δ                 (the running integral q' = v, augmented: Δq = h v̄)
//! ```
//!
//! This is the linearly-implicit Euler method on the state augmented with q = ∫v (∂q'/∂c = ∂v/∂c,
//! ∂q'/∂q = 0, so q needs no place in the LU); it is L-stable for any stiffness, general for any
//! m_i, and costs one LU of the n_c × n_c matrix per substep. The LU is done in place, with partial
//! pivoting, in a matrix allocated once.
//!
//! **Time is explicit**, as in method 1: the reference is taken at the substep start. Augmenting the
//! state with t as well (t' = 1) adds `h² f_t` to the right-hand side and `h ∂v/∂t` to v̄; both are
//! computed exactly (t seeded as a dual number, y_r's derivatives carry it) and can be switched on
//! (`Controller::set_rosenbrock_time_term`), but they are off by default because they break
//! Example 2 at T = 1 ms with one substep: y is held at y_k while y_r(t) moves by up to y_r'·T =
//! 0.005 over the tick, half the tanh width ς = 0.01, so χ_{i,1}/ς sweeps O(1) within one tick when
//! y crosses the reference; ∂v/∂t ~ G·∂²α/∂y∂t (G ~ 1e6) is then extrapolated linearly across a
//! strongly nonlinear tanh band and the held average is off by thousands (subsystem 2 loses the
//! reference at t ≈ 0.53 s and never recovers). With time explicit both examples meet spec §7 at 1 ms
//! and at 0.1 ms (`tests/tests/suite/controller_closed_loop.rs`); the time-augmented variant needs ~10
//! substeps at 1 ms.
//!
//! Jacobian columns are cheap to get exactly because a column seeded on subsystem i's θ or ε̂ moves
//! only subsystem i's rows; a column of x̂_{i,q} also moves the subsystems whose last-step FLS reads
//! x̂_{i,q}. Only those subsystems are evaluated per column.

use super::law::Law;
use super::params::{ControllerParams, MAX_ORDER, Method};
use nalgebra::{DMatrix, DVector};
use num_dual::Dual64;

/// Scratch buffers, allocated once by `Controller::new`; `step` allocates nothing.
#[derive(Debug, Clone)]
pub(crate) struct Workspace {
    /// ċ in f64.
    pub ds: Vec<f64>,
    /// v_i in f64.
    pub v: Vec<f64>,
    /// G_i.
    pub g: Vec<f64>,
    /// x̂_{i,m} index of each subsystem.
    pub last_xhat: Vec<usize>,
    /// The rows (state indices) each subsystem's law writes.
    pub sub_rows: Vec<Vec<usize>>,
    /// The subsystems a column seed moves.
    pub col_subs: Vec<Vec<usize>>,
    /// The state as duals (one seeded entry at a time).
    pub sd: Vec<Dual64>,
    /// ċ as duals.
    pub dsd: Vec<Dual64>,
    /// J = ∂f/∂c, then overwritten by the LU of I - hJ.
    pub jac: DMatrix<f64>,
    /// ∂v/∂c (n × n_c).
    pub jv: DMatrix<f64>,
    /// f_t.
    pub ft: Vec<f64>,
    /// ∂v/∂t.
    pub vt: Vec<f64>,
    /// Right-hand side, then the solution Δ.
    pub rhs: DVector<f64>,
    /// Row permutation of the LU.
    pub perm: Vec<usize>,
    /// Rosenbrock: include the ∂f/∂t (and ∂v/∂t) terms, i.e. treat t as a state (off by default,
    /// see the module docs).
    pub time_term: bool,
    /// The open-loop RK4 of a gap tick ([`applied_rk4_substep`]): the four stages and the stage state.
    pub rk: [Vec<f64>; 5],
}

impl Workspace {
    pub fn new(p: &ControllerParams) -> Self {
        let n = p.subsystems.len();
        let nc = p.n_state;
        let mut sub_rows = vec![Vec::new(); n];
        let mut last_xhat = Vec::with_capacity(n);
        for (i, sp) in p.subsystems.iter().enumerate() {
            let rows = &mut sub_rows[i];
            rows.extend(sp.xhat_off..sp.xhat_off + sp.order);
            for st in sp.steps.iter().flatten() {
                rows.extend(st.theta_global..st.theta_global + st.fls.n_rules());
            }
            rows.push(sp.eps_off);
            last_xhat.push(sp.xhat_off + sp.order - 1);
        }
        let mut col_subs = vec![Vec::new(); nc];
        for (i, rows) in sub_rows.iter().enumerate() {
            for &r in rows {
                col_subs[r].push(i);
            }
        }
        for (i, sp) in p.subsystems.iter().enumerate() {
            if let Some(st) = &sp.steps[sp.order - 1] {
                for &gidx in &st.global {
                    if !col_subs[gidx].contains(&i) {
                        col_subs[gidx].push(i);
                    }
                }
            }
        }
        Workspace {
            ds: vec![0.0; nc],
            v: vec![0.0; n],
            g: vec![0.0; n],
            last_xhat,
            sub_rows,
            col_subs,
            sd: vec![Dual64::from(0.0); nc],
            dsd: vec![Dual64::from(0.0); nc],
            jac: DMatrix::zeros(nc, nc),
            jv: DMatrix::zeros(n, nc),
            ft: vec![0.0; nc],
            vt: vec![0.0; n],
            rhs: DVector::zeros(nc),
            perm: vec![0; nc],
            time_term: false,
            rk: std::array::from_fn(|_| vec![0.0; nc]),
        }
    }
}

/// y_{i,r}^(k)(t), k = 0..=MAX_ORDER, for subsystem i.
#[inline]
fn yr_f64(p: &ControllerParams, i: usize, t: f64) -> [f64; MAX_ORDER + 1] {
    let mut yr = [0.0; MAX_ORDER + 1];
    p.reference.outputs[i].derivatives(t, &mut yr);
    yr
}

/// ċ, v and G at (t, y, c) in f64.
pub(crate) fn eval_f64(
    p: &ControllerParams,
    frozen: bool,
    t: f64,
    y: &[f64],
    s: &[f64],
    ds: &mut [f64],
    v: &mut [f64],
    g: &mut [f64],
) {
    for (i, sp) in p.subsystems.iter().enumerate() {
        let law = Law { sub: sp, frozen };
        let yr = yr_f64(p, i, t);
        let out = law.subsystem_rhs(y[i], &yr, s, Some(&mut *ds));
        v[i] = out.v;
        g[i] = out.g;
    }
}

/// ċ at (t, y, c) with each observer's last equation fed the command the plant applied, `v_app`,
/// instead of the law's own v: x̂'_{i,m} = θ_{i,m}ᵀφ_{i,m} + k_{i,m}(y_i - x̂_{i,1}) + v_app,i (21).
/// That is the controller's ODE over a tick it never answered (a gap, `gap.rs`). Into `ds`.
fn eval_applied(
    p: &ControllerParams,
    ws_v: &mut [f64],
    ws_g: &mut [f64],
    last_xhat: &[usize],
    frozen: bool,
    t: f64,
    y: &[f64],
    v_app: &[f64],
    s: &[f64],
    ds: &mut [f64],
) {
    eval_f64(p, frozen, t, y, s, ds, ws_v, ws_g);
    for (i, &idx) in last_xhat.iter().enumerate() {
        ds[idx] += v_app[i] - ws_v[i];
    }
}

/// One classical RK4 substep of length h from (t, c) of the controller's ODE with the applied
/// command `v_app` held (see [`eval_applied`]). With v given, the loop v → x̂_{i,m} → χ_{i,m} → v
/// that makes the law stiff (module docs) is open, and what is left evolves on the plant's time
/// scale, so an explicit fourth-order step is accurate at the loop's substep (the gap test in
/// `controller.rs` checks it against 50× the substeps).
pub(crate) fn applied_rk4_substep(
    p: &ControllerParams,
    ws: &mut Workspace,
    frozen: bool,
    t: f64,
    h: f64,
    y: &[f64],
    v_app: &[f64],
    s: &mut [f64],
) {
    let Workspace {
        v,
        g,
        last_xhat,
        rk,
        ..
    } = ws;
    let [k1, k2, k3, k4, tmp] = rk;
    // tmp = s + a·h·k, the state a stage is evaluated at.
    let at = |tmp: &mut [f64], k: &[f64], a: f64| {
        for ((x, s0), d) in tmp.iter_mut().zip(s.iter()).zip(k.iter()) {
            *x = s0 + a * h * d;
        }
    };
    eval_applied(p, v, g, last_xhat, frozen, t, y, v_app, s, k1);
    at(tmp, k1, 0.5);
    eval_applied(p, v, g, last_xhat, frozen, t + 0.5 * h, y, v_app, tmp, k2);
    at(tmp, k2, 0.5);
    eval_applied(p, v, g, last_xhat, frozen, t + 0.5 * h, y, v_app, tmp, k3);
    at(tmp, k3, 1.0);
    eval_applied(p, v, g, last_xhat, frozen, t + h, y, v_app, tmp, k4);
    for (r, x) in s.iter_mut().enumerate() {
        *x += h / 6.0 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r]);
    }
}

/// One semi-implicit frozen-G substep of length h from (t, c); adds v̄ into `vbar`.
pub(crate) fn semi_implicit_substep(
    p: &ControllerParams,
    ws: &mut Workspace,
    frozen: bool,
    t: f64,
    h: f64,
    y: &[f64],
    s: &mut [f64],
    vbar: &mut [f64],
) {
    eval_f64(p, frozen, t, y, s, &mut ws.ds, &mut ws.v, &mut ws.g);
    for (x, d) in s.iter_mut().zip(ws.ds.iter()) {
        *x += h * d;
    }
    for i in 0..ws.v.len() {
        let idx = ws.last_xhat[i];
        // Undo the explicit update of x̂_{i,m} and apply the frozen-G backward-Euler one.
        s[idx] -= h * ws.ds[idx];
        let delta = h * ws.ds[idx] / (1.0 + h * ws.g[i]);
        s[idx] += delta;
        vbar[i] += ws.v[i] - ws.g[i] * delta;
    }
}

/// f, v, J = ∂f/∂c, ∂v/∂c (and f_t, v_t if `ws.time_term`) at (t, y, c), exactly (forward-mode
/// AD). f and v go to `ws.ds`, `ws.v`; G to `ws.g`.
pub(crate) fn jacobian(
    p: &ControllerParams,
    ws: &mut Workspace,
    frozen: bool,
    t: f64,
    y: &[f64],
    s: &[f64],
) {
    for (d, &x) in ws.sd.iter_mut().zip(s.iter()) {
        *d = Dual64::from(x);
    }
    if ws.time_term {
        // The time column: t seeded, the state constant. Gives f and v on the real parts.
        let td = Dual64::new(t, 1.0);
        for (i, sp) in p.subsystems.iter().enumerate() {
            let law = Law { sub: sp, frozen };
            let mut yr = [Dual64::from(0.0); MAX_ORDER + 1];
            p.reference.outputs[i].derivatives(td, &mut yr);
            let out = law.subsystem_rhs(y[i], &yr, &ws.sd, Some(&mut ws.dsd));
            ws.v[i] = out.v.re;
            ws.vt[i] = out.v.eps;
            ws.g[i] = out.g;
            for &r in &ws.sub_rows[i] {
                ws.ds[r] = ws.dsd[r].re;
                ws.ft[r] = ws.dsd[r].eps;
            }
        }
    } else {
        eval_f64(p, frozen, t, y, s, &mut ws.ds, &mut ws.v, &mut ws.g);
    }
    // The state columns.
    ws.jac.fill(0.0);
    ws.jv.fill(0.0);
    let nc = s.len();
    for c in 0..nc {
        ws.sd[c].eps = 1.0;
        for &i in &ws.col_subs[c] {
            let sp = &p.subsystems[i];
            let law = Law { sub: sp, frozen };
            let mut yr = [Dual64::from(0.0); MAX_ORDER + 1];
            let yrf = yr_f64(p, i, t);
            for (a, b) in yr.iter_mut().zip(yrf.iter()) {
                *a = Dual64::from(*b);
            }
            let out = law.subsystem_rhs(y[i], &yr, &ws.sd, Some(&mut ws.dsd));
            ws.jv[(i, c)] = out.v.eps;
            for &r in &ws.sub_rows[i] {
                ws.jac[(r, c)] = ws.dsd[r].eps;
            }
        }
        ws.sd[c].eps = 0.0;
    }
}

/// Why a Rosenbrock substep could not be taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Singular;

/// One linearly-implicit Euler substep of length h from (t, c); adds v̄ into `vbar`.
pub(crate) fn rosenbrock_substep(
    p: &ControllerParams,
    ws: &mut Workspace,
    frozen: bool,
    t: f64,
    h: f64,
    y: &[f64],
    s: &mut [f64],
    vbar: &mut [f64],
) -> Result<(), Singular> {
    jacobian(p, ws, frozen, t, y, s);
    let nc = s.len();
    let tt = if ws.time_term { 1.0 } else { 0.0 };
    for r in 0..nc {
        ws.rhs[r] = h * ws.ds[r] + tt * h * h * ws.ft[r];
    }
    // M = I - h J, in place.
    for c in 0..nc {
        for r in 0..nc {
            let j = ws.jac[(r, c)];
            ws.jac[(r, c)] = if r == c { 1.0 - h * j } else { -h * j };
        }
    }
    lu_in_place(&mut ws.jac, &mut ws.perm)?;
    lu_solve(&ws.jac, &ws.perm, &mut ws.rhs);
    for r in 0..nc {
        s[r] += ws.rhs[r];
    }
    for i in 0..ws.v.len() {
        let mut dv = 0.0;
        for c in 0..nc {
            dv += ws.jv[(i, c)] * ws.rhs[c];
        }
        vbar[i] += ws.v[i] + dv + tt * h * ws.vt[i];
    }
    Ok(())
}

/// LU with partial pivoting, in place: afterwards `a` holds L (unit diagonal, below) and U, and
/// row i of PA is row `perm[i]` of A. Fails on an exactly zero or non-finite pivot.
pub(crate) fn lu_in_place(a: &mut DMatrix<f64>, perm: &mut [usize]) -> Result<(), Singular> {
    let n = a.nrows();
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    for k in 0..n {
        let mut piv = k;
        let mut best = a[(k, k)].abs();
        for r in k + 1..n {
            let v = a[(r, k)].abs();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if !(best > 0.0 && best.is_finite()) {
            return Err(Singular);
        }
        if piv != k {
            a.swap_rows(k, piv);
            perm.swap(k, piv);
        }
        let inv = 1.0 / a[(k, k)];
        for r in k + 1..n {
            a[(r, k)] *= inv;
        }
        for c in k + 1..n {
            let akc = a[(k, c)];
            if akc != 0.0 {
                for r in k + 1..n {
                    let l = a[(r, k)];
                    a[(r, c)] -= l * akc;
                }
            }
        }
    }
    Ok(())
}

/// Solves A x = b with the output of [`lu_in_place`]; `b` is overwritten by x. No allocation.
pub(crate) fn lu_solve(lu: &DMatrix<f64>, perm: &[usize], b: &mut DVector<f64>) {
    let n = lu.nrows();
    // b <- P b, i.e. b[i] <- b[perm[i]], in place by following the permutation's cycles (a bit mask
    // marks the visited indices; past 64 rows a scratch-free O(n²) walk does the same).
    let mut visited_mask: u64 = 0;
    if n <= 64 {
        for start in 0..n {
            if visited_mask & (1 << start) != 0 {
                continue;
            }
            // Gather along the cycle: new[i] = old[perm[i]].
            let first = b[start];
            let mut i = start;
            loop {
                visited_mask |= 1 << i;
                let src = perm[i];
                if src == start {
                    b[i] = first;
                    break;
                }
                b[i] = b[src];
                i = src;
            }
        }
    } else {
        gather_by_cycles_large(perm, b);
    }
    // L y = P b (unit lower).
    for c in 0..n {
        let yc = b[c];
        if yc != 0.0 {
            for r in c + 1..n {
                b[r] -= lu[(r, c)] * yc;
            }
        }
    }
    // U x = y.
    for c in (0..n).rev() {
        b[c] /= lu[(c, c)];
        let xc = b[c];
        if xc != 0.0 {
            for r in 0..c {
                b[r] -= lu[(r, c)] * xc;
            }
        }
    }
}

/// `b[i] <- b[perm[i]]` for more than 64 rows, without scratch memory: a cycle is processed from its
/// smallest index, and an index is the smallest of its cycle iff no index on the cycle is smaller.
fn gather_by_cycles_large(perm: &[usize], b: &mut DVector<f64>) {
    let n = perm.len();
    for start in 0..n {
        // Is `start` the smallest index on its cycle?
        let mut i = perm[start];
        let mut smallest = true;
        while i != start {
            if i < start {
                smallest = false;
                break;
            }
            i = perm[i];
        }
        if !smallest {
            continue;
        }
        let first = b[start];
        let mut i = start;
        loop {
            let src = perm[i];
            if src == start {
                b[i] = first;
                break;
            }
            b[i] = b[src];
            i = src;
        }
    }
}

/// What the stiffness check of the frozen-G scheme measured at its worst probe state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessFigure {
    /// ρ(I + h D J): the linear amplification of one frozen-G substep (D divides each x̂_{i,m} row
    /// by 1 + h G_i, which is exactly what the scheme does).
    pub rho_semi: f64,
    /// ρ((I - h J)⁻¹): the amplification of the L-stable linearly-implicit step at the same state
    /// (≈ that of the exact flow for the slow modes; <= 1 wherever the ODE itself is not growing).
    pub rho_reference: f64,
    /// h·ρ(J + Σ G_i e_{x̂_{i,m}} e_{x̂_{i,m}}ᵀ): the stiffness left once the -G_i diagonal entries are
    /// removed. Informative only (see the module docs for why it is not the criterion).
    pub h_rho_rest: f64,
}

impl StiffnessFigure {
    /// The criterion: the frozen-G step amplifies no mode more than the L-stable step does (up to
    /// 1e-3 for eigenvalue rounding): ρ_semi <= max(1, ρ_reference) + 1e-3.
    pub fn passes(&self) -> bool {
        self.rho_semi <= self.rho_reference.max(1.0) + 1e-3
    }

    /// ρ_semi / max(1, ρ_reference): the worse the larger; the check passes below ~1.
    pub fn ratio(&self) -> f64 {
        self.rho_semi / self.rho_reference.max(1.0)
    }
}

/// The stiffness check of the frozen-G scheme (see the module docs), over the probe states: the
/// initial state with ε̂_i ∈ {ε̂_i(0), 0.3, 1} and y_i = y_{i,r}(0) + d ς_i for d ∈ {0, 1/2, 3}, at
/// t = 0 (d = 0 is where the tanh slope, hence G, is largest; d = 1/2 where its second derivative
/// is large; d = 3 is outside the band). Returns the figure of the worst probe (largest
/// [`StiffnessFigure::ratio`]). Allocates; call it at set-up only.
pub fn stiffness_figure(p: &ControllerParams, h: f64) -> StiffnessFigure {
    let mut ws = Workspace::new(p);
    let s0 = p.initial_state();
    let n = p.subsystems.len();
    let nc = p.n_state;
    let mut worst = StiffnessFigure {
        rho_semi: 0.0,
        rho_reference: 0.0,
        h_rho_rest: 0.0,
    };
    let mut worst_ratio = f64::NEG_INFINITY;
    for eps in [None, Some(0.3), Some(1.0)] {
        for d in [0.0, 0.5, 3.0] {
            let mut s = s0.clone();
            let mut y = vec![0.0; n];
            for (i, sp) in p.subsystems.iter().enumerate() {
                if let Some(e) = eps {
                    s[sp.eps_off] = e;
                }
                y[i] = p.reference.outputs[i].value(0.0) + d * sp.varsigma;
            }
            jacobian(p, &mut ws, false, 0.0, &y, &s);
            let eye = DMatrix::<f64>::identity(nc, nc);
            let mut rest = ws.jac.clone();
            let mut semi = &eye + &ws.jac * h;
            for i in 0..n {
                let idx = ws.last_xhat[i];
                rest[(idx, idx)] += ws.g[i];
                let scale = 1.0 / (1.0 + h * ws.g[i]);
                for c in 0..nc {
                    semi[(idx, c)] = eye[(idx, c)] + h * ws.jac[(idx, c)] * scale;
                }
            }
            let reference = (&eye - &ws.jac * h)
                .try_inverse()
                .map_or(f64::INFINITY, |m| spectral_radius(&m));
            let fig = StiffnessFigure {
                rho_semi: spectral_radius(&semi),
                rho_reference: reference,
                h_rho_rest: h * spectral_radius(&rest),
            };
            let r = if fig.ratio().is_nan() {
                f64::INFINITY
            } else {
                fig.ratio()
            };
            if r > worst_ratio {
                worst_ratio = r;
                worst = fig;
            }
        }
    }
    worst
}

/// ρ(m) from the real Schur form; if that does not converge, the ∞-norm (an upper bound).
pub(crate) fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    if m.iter().any(|x| !x.is_finite()) {
        return f64::INFINITY;
    }
    let inf_norm = (0..m.nrows())
        .map(|r| m.row(r).iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    match nalgebra::linalg::Schur::try_new(m.clone(), 1e-14, 100_000) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max),
        None => inf_norm,
    }
}

/// The verdict for [`Method::SemiImplicit`] with some m_i > 2 (always Ok otherwise).
pub(crate) fn check_semi_implicit(p: &ControllerParams, h: f64) -> Result<(), StiffnessFigure> {
    if p.method != Method::SemiImplicit || p.subsystems.iter().all(|s| s.order == 2) {
        return Ok(());
    }
    let fig = stiffness_figure(p, h);
    if fig.passes() { Ok(()) } else { Err(fig) }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::fls::Fls;
    use crate::params::{StepFls, SubsystemDesign, SubsystemParams};
    use crate::reference::{RefSignal, Reference, Sine};

    /// An FLS of five rules with the centres `centres` (the same on every input) and one width.
    fn step(
        inputs: &[(usize, usize)],
        centres: [f64; 5],
        width: f64,
        gamma: f64,
        sigma: f64,
    ) -> Option<StepFls> {
        let n_in = inputs.len();
        let c: Vec<f64> = centres
            .iter()
            .flat_map(|&c| std::iter::repeat_n(c, n_in))
            .collect();
        let fls = Fls::new(n_in, c.clone(), vec![width; c.len()]).unwrap();
        Some(StepFls::new(fls, inputs.to_vec(), gamma, sigma, vec![0.0; 5]).unwrap())
    }

    /// A subsystem with x̂_i(0) = 0 and ε̂_i(0) = 0.
    #[allow(clippy::too_many_arguments)]
    fn subsystem(
        k: &[f64],
        c: &[f64],
        gamma_bar: f64,
        sigma_bar: f64,
        varsigma: f64,
        tau: f64,
        steps: Vec<Option<StepFls>>,
    ) -> SubsystemParams {
        SubsystemParams::new(SubsystemDesign {
            order: k.len(),
            k: k.to_vec(),
            c: c.to_vec(),
            gamma_bar,
            sigma_bar,
            varsigma,
            tau,
            xhat0: vec![0.0; k.len()],
            eps_hat0: 0.0,
            steps,
        })
        .unwrap()
    }

    fn sines(s: &[(f64, f64, f64)]) -> RefSignal {
        RefSignal {
            offset: 0.0,
            sines: s
                .iter()
                .map(|&(amplitude, omega, phase)| Sine {
                    amplitude,
                    omega,
                    phase,
                })
                .collect(),
        }
    }

    /// The controller parameters of `configs/example{n}.toml` (n = 1, 2, 3), written out (this crate
    /// reads no config files). fuzzloop-controller's tests build the same from the files.
    pub(crate) fn example_params(n: usize) -> ControllerParams {
        const C1: [f64; 5] = [2.0, 1.0, 0.0, -1.0, -2.0];
        const ALL4: [(usize, usize); 4] = [(0, 0), (0, 1), (1, 0), (1, 1)];
        let sin_t = || sines(&[(1.0, 1.0, 0.0)]);
        let (subsystems, outputs, method) = match n {
            1 => (
                vec![
                    subsystem(
                        &[3.0, 20.0],
                        &[4.0, 10.0],
                        6.0,
                        0.1,
                        0.01,
                        10.0,
                        vec![
                            step(&[(0, 0)], C1, 4.0, 8.0, 2.0),
                            step(&ALL4, C1, 4.0, 9.0, 2.0),
                        ],
                    ),
                    subsystem(
                        &[2.0, 30.0],
                        &[5.0, 11.0],
                        6.0,
                        0.1,
                        0.01,
                        10.0,
                        vec![
                            step(&[(1, 0)], C1, 4.0, 8.0, 3.0),
                            step(&ALL4, C1, 4.0, 10.0, 3.0),
                        ],
                    ),
                ],
                vec![sin_t(), sin_t()],
                Method::SemiImplicit,
            ),
            2 => {
                let half_pi = std::f64::consts::FRAC_PI_2;
                (
                    vec![
                        subsystem(
                            &[3.0, 25.0],
                            &[2.0, 7.0],
                            6.0,
                            0.1,
                            0.01,
                            20.0,
                            vec![
                                None,
                                step(&[(1, 0)], [4.0, 2.0, 0.0, -2.0, -4.0], 2.0, 8.0, 4.0),
                            ],
                        ),
                        subsystem(
                            &[4.0, 50.0],
                            &[3.0, 8.0],
                            6.0,
                            0.1,
                            0.01,
                            20.0,
                            vec![None, step(&[(0, 1)], C1, 3.0, 8.0, 5.0)],
                        ),
                    ],
                    vec![
                        sines(&[(5.0, 1.0, 0.0), (2.0, 0.5, 0.0)]),
                        sines(&[(3.0, 2.0, half_pi), (1.0, 1.0, half_pi)]),
                    ],
                    Method::SemiImplicit,
                )
            }
            _ => (
                vec![subsystem(
                    &[12.0, 48.0, 64.0],
                    &[3.0, 3.0, 4.0],
                    6.0,
                    0.5,
                    0.1,
                    1.0,
                    vec![
                        step(&[(0, 0)], C1, 4.0, 2.0, 1.0),
                        step(&[(0, 0), (0, 1)], C1, 4.0, 2.0, 1.0),
                        step(&[(0, 0), (0, 1), (0, 2)], C1, 4.0, 2.0, 1.0),
                    ],
                )],
                vec![sin_t()],
                Method::Rosenbrock,
            ),
        };
        ControllerParams::new(subsystems, Reference { outputs }, method, 1).unwrap()
    }

    /// A deterministic pseudo-random number in [-1, 1).
    fn rnd(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// The AD Jacobian (state columns, ∂v/∂c, f_t and v_t) against 4th-order central differences
    /// of the f64 law. The law's second derivatives reach ~1e6-1e9 (the G·χ_m structure), so a
    /// step of 1e-5 on O(1) states gives truncation ~ h⁴·f⁽⁵⁾ and rounding ~ 1e-16·|f|/h; the
    /// comparison is relative to the column's largest entry with tolerance 1e-5.
    #[test]
    fn jacobian_matches_finite_differences() {
        for ex in [1, 2, 3] {
            let p = example_params(ex);
            let mut ws = Workspace::new(&p);
            ws.time_term = true;
            let nc = p.n_state;
            let n = p.subsystems.len();
            let mut seed = 42 + ex as u64;
            for _trial in 0..3 {
                let mut s: Vec<f64> = (0..nc).map(|_| 0.5 * rnd(&mut seed)).collect();
                for sp in &p.subsystems {
                    s[sp.eps_off] = s[sp.eps_off].abs();
                }
                let y: Vec<f64> = (0..n).map(|_| rnd(&mut seed)).collect();
                let t = 1.0 + rnd(&mut seed);
                jacobian(&p, &mut ws, false, t, &y, &s);
                let f = |s: &[f64], t: f64| {
                    let mut ds = vec![0.0; nc];
                    let mut v = vec![0.0; n];
                    let mut g = vec![0.0; n];
                    eval_f64(&p, false, t, &y, s, &mut ds, &mut v, &mut g);
                    ds.extend_from_slice(&v);
                    ds
                };
                let base = f(&s, t);
                for r in 0..nc {
                    assert!((base[r] - ws.ds[r]).abs() <= 1e-12 * (1.0 + base[r].abs()));
                }
                let fd = |plus: &dyn Fn(f64) -> Vec<f64>, e: f64| -> Vec<f64> {
                    let (a, b, c, d) = (plus(2.0 * e), plus(e), plus(-e), plus(-2.0 * e));
                    (0..a.len())
                        .map(|r| (-a[r] + 8.0 * b[r] - 8.0 * c[r] + d[r]) / (12.0 * e))
                        .collect()
                };
                // Rounding in the differences is ~ 1e-16·|f|/1e-5 = 1e-11·|f|.
                let fscale = base.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                let check = |ad: &dyn Fn(usize) -> f64, num: &[f64], what: &str| {
                    let scale = num.iter().fold(1.0f64, |m, x| m.max(x.abs())) + 1e-4 * fscale;
                    for r in 0..num.len() {
                        let err = (ad(r) - num[r]).abs();
                        assert!(
                            err <= 1e-5 * scale,
                            "ex{ex} {what} row {r}: AD {} vs FD {} (scale {scale})",
                            ad(r),
                            num[r]
                        );
                    }
                };
                for c in 0..nc {
                    let num = fd(
                        &|e| {
                            let mut sp = s.clone();
                            sp[c] += e;
                            f(&sp, t)
                        },
                        1e-5,
                    );
                    check(
                        &|r| {
                            if r < nc {
                                ws.jac[(r, c)]
                            } else {
                                ws.jv[(r - nc, c)]
                            }
                        },
                        &num,
                        &format!("column {c}"),
                    );
                }
                let num = fd(&|e| f(&s, t + e), 1e-5);
                check(
                    &|r| if r < nc { ws.ft[r] } else { ws.vt[r - nc] },
                    &num,
                    "time column",
                );
            }
        }
    }

    #[test]
    fn lu_solves_with_pivoting() {
        // A needs a row swap at the first column.
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.0, 2.0, 1.0, 4.0, //
                3.0, 1.0, -1.0, 0.5, //
                1.0, -2.0, 5.0, 1.0, //
                2.0, 0.0, 1.0, -3.0,
            ],
        );
        let x = DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0]);
        let mut b = &a * &x;
        let mut lu = a.clone();
        let mut perm = vec![0; 4];
        lu_in_place(&mut lu, &mut perm).unwrap();
        lu_solve(&lu, &perm, &mut b);
        assert!((b - x).norm() < 1e-12);
    }

    #[test]
    fn lu_large_permutation_path() {
        let n = 70;
        let a = DMatrix::from_fn(n, n, |r, c| {
            let v = ((r * 7 + c * 13) % 17) as f64 - 8.0;
            if r == (c + 5) % n { v + 40.0 } else { v }
        });
        let x = DVector::from_fn(n, |r, _| (r as f64).sin());
        let mut b = &a * &x;
        let mut lu = a.clone();
        let mut perm = vec![0; n];
        lu_in_place(&mut lu, &mut perm).unwrap();
        lu_solve(&lu, &perm, &mut b);
        let err = (b - x).norm();
        assert!(err < 1e-9, "{err}");
    }

    #[test]
    fn lu_refuses_singular() {
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut perm = vec![0; 2];
        assert_eq!(lu_in_place(&mut a, &mut perm), Err(Singular));
    }

    #[test]
    fn spectral_radius_of_known_matrices() {
        let m = DMatrix::from_row_slice(2, 2, &[0.0, -4.0, 1.0, 0.0]); // eigenvalues ±2i
        assert!((spectral_radius(&m) - 2.0).abs() < 1e-12);
        let m = DMatrix::from_row_slice(3, 3, &[-5.0, 1e3, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 2.0]);
        assert!((spectral_radius(&m) - 5.0).abs() < 1e-9);
    }
}
