//! The Tong–Li law in continuous time: observer (21), backstepping chain α_{i,1..m_i} with H_{i,j}
//! (42, 47/59, 69), command v_i = α_{i,m_i}, and the adaptive laws for θ (43, 56/63, 70) and ε̂ (44).
//! Spec §2-§5. Everything is generic over the scalar [`Real`].
//!
//! # The chain and its derivatives
//!
//! Coordinates (34): χ_{i,1} = y_i - y_{i,r}, χ_{i,j} = x̂_{i,j} - α_{i,j-1}. Step 1:
//!
//! ```text
//! α_{i,1} = -(c_{i,1} + 1) χ_{i,1} - θ_{i,1}ᵀφ_{i,1}(x̂_{i,1}) + y'_{i,r} - ε̂_i tanh(χ_{i,1}/ς_i)      (42)
//! ```
//!
//! and for j = 2..m_i, with a_y = ∂α_{i,j-1}/∂y_i and D_F the derivative along the known field F,
//!
//! ```text
//! H_{i,j} = θ_{i,j}ᵀφ_{i,j} + k_{i,j}(y_i - x̂_{i,1}) - a_y (x̂_{i,2} + θ_{i,1}ᵀφ_{i,1}) - D_F α_{i,j-1}
//! α_{i,j} = -χ_{i,j-1} - c_{i,j} χ_{i,j} - H_{i,j} - (3/2 + τ_i/2) a_y² χ_{i,j} - (τ_i/2) χ_{i,j}   (47/59, 69)
//! ```
//!
//! F is the vector field of α_{i,j-1}'s own variables: x̂'_{i,k} (21) and θ'_{i,k} (43/56/63) for k < j,
//! ε̂'_i (44), and y_{i,r}^(k) → y_{i,r}^(k+1). To get a_y and D_F α_{i,j-1} exactly, α_{i,j-1} is
//! evaluated in [`Tan2<D>`]: every variable v becomes `v + F_v ε₀ + [v = y] ε₁`, so the result is
//! `α + (D_F α) ε₀ + a_y ε₁`. F itself is computed in `D` (spec §4, trap 1: x̂', θ', ε̂' in the same
//! dual type as everything else, or the higher-order terms are lost). So α_{i,j} in `D` needs
//! α_{i,j-1} in `Tan2<D>`, which needs α_{i,j-2} in `Tan2<Tan2<D>>`, ...: the nesting depth is a
//! type, so each level is its own function ([`Law::alpha1`], [`Law::alpha2`], [`Law::alpha3`]; spec §4, trap 2),
//! capped at [`MAX_ORDER`] = 4. F at level j also needs χ_{i,k} for k < j, hence α_{i,k-1} in `D`:
//! those lower levels are evaluated first, in `D` (cheap for m <= 4).
//!
//! For the last step j = m_i the FLS φ_{i,m_i} may take any x̂ (of any subsystem); it is never
//! differentiated by the chain, so it is evaluated straight from the flat state vector. The F used
//! for α_{i,m_i} is exactly the right-hand side of x̂_{i,k}, θ_{i,k} (k < m_i) and ε̂_i, so it is
//! reused for the controller's ODE ([`Law::subsystem_rhs`]).
//!
//! With adaptation frozen (peer lost) θ' = ε̂' = 0, both in the ODE and inside F, so that H stays the
//! derivative of α along the dynamics actually integrated.

use super::params::{MAX_DIFF_THETA, MAX_ORDER, SubsystemParams};
use super::scalar::{Real, Tan2, lift, parts, tanh_stable};

/// The variables of α_{i,j} for one subsystem, in scalar type `D`: y_i, x̂_{i,1..m}, the θ of the
/// steps j < m_i (packed at their `theta_local` offsets), ε̂_i and y_{i,r}^(0..=MAX_ORDER).
#[derive(Debug, Clone, Copy)]
pub struct Vars<D> {
    /// The measured output y_i (held over the tick).
    pub y: D,
    /// x̂_{i,1..m_i}; entries beyond m_i are 0.
    pub xhat: [D; MAX_ORDER],
    /// θ_{i,j} for the steps j < m_i that have an FLS, packed.
    pub theta: [D; MAX_DIFF_THETA],
    /// ε̂_i.
    pub eps_hat: D,
    /// y_{i,r}^(k), k = 0..=MAX_ORDER.
    pub yr: [D; MAX_ORDER + 1],
}

impl<D: Real> Vars<D> {
    /// All zero.
    pub fn zero() -> Self {
        Vars {
            y: D::zero(),
            xhat: [D::zero(); MAX_ORDER],
            theta: [D::zero(); MAX_DIFF_THETA],
            eps_hat: D::zero(),
            yr: [D::zero(); MAX_ORDER + 1],
        }
    }
}

/// One subsystem's law: its parameters and whether adaptation is frozen.
#[derive(Debug, Clone, Copy)]
pub struct Law<'a> {
    /// The subsystem.
    pub sub: &'a SubsystemParams,
    /// θ' = ε̂' = 0 (see the module docs).
    pub frozen: bool,
}

/// What the last step of the chain produces for one subsystem.
#[derive(Debug, Clone, Copy)]
pub struct TopOut<D> {
    /// The command v_i = α_{i,m_i} (69).
    pub v: D,
    /// H_{i,m_i}.
    pub h: D,
    /// ∂α_{i,m_i-1}/∂y_i.
    pub a_y: D,
    /// χ_{i,1..m_i} (34); entries beyond m_i are 0.
    pub chi: [D; MAX_ORDER],
    /// α_{i,1..m_i-1}; entries from m_i - 1 on are 0.
    pub alpha: [D; MAX_ORDER],
    /// θ_{i,m}ᵀφ_{i,m}(x̂) + k_{i,m}(y_i - x̂_{i,1}): x̂'_{i,m} = base + v (21).
    pub base: D,
    /// G_i = c_{i,m} + (3/2 + τ_i/2) a_y² + τ_i/2: the gain of v on χ_{i,m} (spec §8), real part.
    pub g: f64,
}

/// What one step j >= 2 of the chain produces.
#[derive(Debug, Clone, Copy)]
struct StepOut<D> {
    alpha: D,
    alpha_prev: D,
    chi: D,
    a_y: D,
    h: D,
}

impl<'a> Law<'a> {
    /// A law for subsystem `sub`, adaptation running.
    pub fn new(sub: &'a SubsystemParams) -> Self {
        Law { sub, frozen: false }
    }

    /// θ_{i,j}ᵀφ_{i,j}(x̂̄_{i,j}) for a step j < m_i (0 if the step has no FLS).
    #[inline]
    pub fn own_fhat<D: Real>(&self, j: usize, w: &Vars<D>) -> D {
        match &self.sub.steps[j - 1] {
            Some(st) => st
                .fls
                .eval(|q| w.xhat[st.local[q]], |l| w.theta[st.theta_local + l]),
            None => D::zero(),
        }
    }

    /// Writes into `f` the known vector field of α_{i,j-1}'s variables (see the module docs), given
    /// χ_{i,1..j-1} in `chi[0..j-1]`.
    #[inline]
    fn field<D: Real>(&self, j: usize, w: &Vars<D>, chi: &[D; MAX_ORDER], f: &mut Vars<D>) {
        let sp = self.sub;
        let innov = w.y - w.xhat[0];
        for k in 1..j {
            // x̂'_{i,k} = θ_{i,k}ᵀφ_{i,k} + x̂_{i,k+1} + k_{i,k}(y - x̂_{i,1})  (21)
            let fhat = match &sp.steps[k - 1] {
                Some(st) => {
                    let gchi = chi[k - 1] * st.gamma;
                    let sigma = st.sigma;
                    let off = st.theta_local;
                    let frozen = self.frozen;
                    st.fls.eval_with_basis(
                        |q| w.xhat[st.local[q]],
                        |l| w.theta[off + l],
                        |l, p| {
                            // θ'_{i,k} = γ_{i,k} χ_{i,k} φ_{i,k} - σ_{i,k} θ_{i,k}  (43, 56/63)
                            f.theta[off + l] = if frozen {
                                D::zero()
                            } else {
                                p * gchi - w.theta[off + l] * sigma
                            };
                        },
                    )
                }
                None => D::zero(),
            };
            f.xhat[k - 1] = fhat + w.xhat[k] + innov * sp.k[k - 1];
        }
        // ε̂'_i = γ̄_i χ_{i,1} tanh(χ_{i,1}/ς_i) - σ̄_i ε̂_i  (44)
        f.eps_hat = if self.frozen {
            D::zero()
        } else {
            chi[0] * tanh_stable(chi[0] / sp.varsigma) * sp.gamma_bar - w.eps_hat * sp.sigma_bar
        };
        for q in 0..j {
            f.yr[q] = w.yr[q + 1];
        }
    }

    /// Step j >= 2 of the chain (47/59, 69): α_{i,j} from α_{i,j-1} evaluated by `prev` in
    /// `Tan2<D>`. `chi[0..j-1]` holds χ_{i,1..j-1}; `fhat_j` is θ_{i,j}ᵀφ_{i,j}; `f` receives F.
    #[inline]
    fn chain_step<D: Real>(
        &self,
        j: usize,
        w: &Vars<D>,
        chi: &[D; MAX_ORDER],
        fhat_j: D,
        f: &mut Vars<D>,
        prev: impl FnOnce(&Vars<Tan2<D>>) -> Tan2<D>,
    ) -> StepOut<D> {
        let sp = self.sub;
        *f = Vars::zero();
        self.field(j, w, chi, f);
        let zero = D::zero();
        let one = D::one();
        let n_theta = MAX_DIFF_THETA.min(diff_theta_len(sp));
        let mut we = Vars::<Tan2<D>>::zero();
        we.y = lift(w.y, zero, one);
        for q in 0..sp.order {
            we.xhat[q] = lift(w.xhat[q], f.xhat[q], zero);
        }
        for l in 0..n_theta {
            we.theta[l] = lift(w.theta[l], f.theta[l], zero);
        }
        we.eps_hat = lift(w.eps_hat, f.eps_hat, zero);
        for q in 0..=MAX_ORDER {
            we.yr[q] = lift(w.yr[q], f.yr[q], zero);
        }
        let (alpha_prev, d_f, a_y) = parts(&prev(&we));
        let chi_j = w.xhat[j - 1] - alpha_prev;
        // a_y (x̂_{i,2} + θ_{i,1}ᵀφ_{i,1}) stands for a_y · y'_i (output feedback).
        let y_dot_hat = w.xhat[1] + self.own_fhat(1, w);
        let h = fhat_j + (w.y - w.xhat[0]) * sp.k[j - 1] - a_y * y_dot_hat - d_f;
        let half_tau = 0.5 * sp.tau;
        let alpha = -chi[j - 2]
            - chi_j * sp.c[j - 1]
            - h
            - a_y * a_y * chi_j * (1.5 + half_tau)
            - chi_j * half_tau;
        StepOut {
            alpha,
            alpha_prev,
            chi: chi_j,
            a_y,
            h,
        }
    }

    /// χ_{i,1} = y_i - y_{i,r}.
    #[inline]
    fn chi1<D: Real>(w: &Vars<D>) -> D {
        w.y - w.yr[0]
    }

    /// α_{i,j} for j < m_i, in any scalar type; `None` if j is not in 1..=min(m_i - 1, 3).
    pub fn alpha<D: Real>(&self, j: usize, w: &Vars<D>) -> Option<D> {
        if j == 0 || j >= self.sub.order {
            return None;
        }
        match j {
            1 => Some(self.alpha1(w)),
            2 => Some(self.alpha2(w)),
            3 => Some(self.alpha3(w)),
            _ => None,
        }
    }

    /// α_{i,1} (42).
    #[inline]
    pub fn alpha1<D: Real>(&self, w: &Vars<D>) -> D {
        let sp = self.sub;
        let chi1 = Self::chi1(w);
        -(chi1 * (sp.c[0] + 1.0)) - self.own_fhat(1, w) + w.yr[1]
            - w.eps_hat * tanh_stable(chi1 / sp.varsigma)
    }

    /// α_{i,2} (59) for m_i >= 3.
    #[inline]
    pub fn alpha2<D: Real>(&self, w: &Vars<D>) -> D {
        let mut chi = [D::zero(); MAX_ORDER];
        chi[0] = Self::chi1(w);
        let mut f = Vars::zero();
        self.chain_step(2, w, &chi, self.own_fhat(2, w), &mut f, |we| {
            self.alpha1(we)
        })
        .alpha
    }

    /// α_{i,3} (59) for m_i = 4.
    #[inline]
    pub fn alpha3<D: Real>(&self, w: &Vars<D>) -> D {
        let mut chi = [D::zero(); MAX_ORDER];
        chi[0] = Self::chi1(w);
        chi[1] = w.xhat[1] - self.alpha1(w);
        let mut f = Vars::zero();
        self.chain_step(3, w, &chi, self.own_fhat(3, w), &mut f, |we| {
            self.alpha2(we)
        })
        .alpha
    }

    /// Builds the `Vars` of this subsystem from the flat state `s`, the measured y_i and the
    /// reference derivatives `yr`.
    #[inline]
    pub fn vars_from_state<D: Real>(&self, y: D, yr: &[D; MAX_ORDER + 1], s: &[D]) -> Vars<D> {
        let sp = self.sub;
        let mut w = Vars::zero();
        w.y = y;
        w.xhat[..sp.order].copy_from_slice(&s[sp.xhat_off..sp.xhat_off + sp.order]);
        for st in sp.steps[..sp.order - 1].iter().flatten() {
            let n = st.fls.n_rules();
            w.theta[st.theta_local..st.theta_local + n]
                .copy_from_slice(&s[st.theta_global..st.theta_global + n]);
        }
        w.eps_hat = s[sp.eps_off];
        w.yr = *yr;
        w
    }

    /// The whole law for this subsystem at state `s` (flat, all subsystems; only this subsystem's
    /// x̂, θ, ε̂ and the x̂ inputs of φ_{i,m} are read): the command and the chain quantities, and, if
    /// `ds` is given, this subsystem's rows of the controller ODE written into `ds` (same layout).
    pub fn subsystem_rhs<D: Real>(
        &self,
        y: f64,
        yr: &[D; MAX_ORDER + 1],
        s: &[D],
        ds: Option<&mut [D]>,
    ) -> TopOut<D> {
        let sp = self.sub;
        let m = sp.order;
        let yd = D::from(y);
        let w = self.vars_from_state(yd, yr, s);
        // f̂_{i,m} = θ_{i,m}ᵀ φ_{i,m}(x̂), inputs from any subsystem (21, 69).
        let top = sp.steps[m - 1].as_ref();
        let fhat_m = match top {
            Some(st) => st.fls.eval(|q| s[st.global[q]], |l| s[st.theta_global + l]),
            None => D::zero(),
        };
        let mut chi = [D::zero(); MAX_ORDER];
        let mut alpha = [D::zero(); MAX_ORDER];
        chi[0] = yd - w.yr[0];
        let mut f = Vars::zero();
        let out = match m {
            2 => self.chain_step(2, &w, &chi, fhat_m, &mut f, |we| self.alpha1(we)),
            3 => {
                alpha[0] = self.alpha1(&w);
                chi[1] = w.xhat[1] - alpha[0];
                self.chain_step(3, &w, &chi, fhat_m, &mut f, |we| self.alpha2(we))
            }
            _ => {
                // m = 4 (validated: 2 <= m <= MAX_ORDER = 4).
                alpha[0] = self.alpha1(&w);
                chi[1] = w.xhat[1] - alpha[0];
                alpha[1] = self.alpha2(&w);
                chi[2] = w.xhat[2] - alpha[1];
                self.chain_step(4, &w, &chi, fhat_m, &mut f, |we| self.alpha3(we))
            }
        };
        chi[m - 1] = out.chi;
        alpha[m - 2] = out.alpha_prev;
        let v = out.alpha;
        let base = fhat_m + (yd - w.xhat[0]) * sp.k[m - 1];
        let a_y = out.a_y.re();
        let g = sp.c[m - 1] + (1.5 + 0.5 * sp.tau) * a_y * a_y + 0.5 * sp.tau;
        if let Some(ds) = ds {
            // x̂'_{i,k}, k < m, θ'_{i,k}, k < m, and ε̂'_i are F (see the module docs).
            ds[sp.xhat_off..sp.xhat_off + m - 1].copy_from_slice(&f.xhat[..m - 1]);
            // x̂'_{i,m} = θ_{i,m}ᵀφ_{i,m}(x̂) + k_{i,m}(y - x̂_{i,1}) + v_i  (21)
            ds[sp.xhat_off + m - 1] = base + v;
            for st in sp.steps[..m - 1].iter().flatten() {
                let n = st.fls.n_rules();
                ds[st.theta_global..st.theta_global + n]
                    .copy_from_slice(&f.theta[st.theta_local..st.theta_local + n]);
            }
            if let Some(st) = top {
                // θ'_{i,m} = γ_{i,m} χ_{i,m} φ_{i,m} - σ_{i,m} θ_{i,m}  (63, 70)
                let off = st.theta_global;
                if self.frozen {
                    for d in &mut ds[off..off + st.fls.n_rules()] {
                        *d = D::zero();
                    }
                } else {
                    let gchi = out.chi * st.gamma;
                    st.fls.basis(
                        |q| s[st.global[q]],
                        |l, p| ds[off + l] = p * gchi - s[off + l] * st.sigma,
                    );
                }
            }
            ds[sp.eps_off] = f.eps_hat;
        }
        TopOut {
            v,
            h: out.h,
            a_y: out.a_y,
            chi,
            alpha,
            base,
            g,
        }
    }
}

/// The number of packed θ entries of the steps j < m_i.
#[inline]
fn diff_theta_len(sp: &SubsystemParams) -> usize {
    sp.steps[..sp.order - 1]
        .iter()
        .flatten()
        .map(|st| st.fls.n_rules())
        .sum()
}
