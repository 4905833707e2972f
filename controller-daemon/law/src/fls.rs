//! Fuzzy logic systems (spec §2, eq. 14-16): singleton fuzzifier, Gaussian memberships, product
//! inference and centre-average defuzzification.
//!
//! ```text
//! f̂(z | θ) = θᵀ φ(z),    φ_l(z) = Π_q μ_{l,q}(z_q) / Σ_k Π_q μ_{k,q}(z_q),    l = 1..N
//! μ_{l,q}(z_q) = exp(-(z_q - c_{l,q})² / w_{l,q})
//! ```
//!
//! The product of Gaussians is `exp(e_l)` with `e_l = -Σ_q (z_q - c_{l,q})² / w_{l,q}`, so
//! `φ_l = exp(e_l - e_max) / Σ_k exp(e_k - e_max)` for any constant `e_max`. Taking `e_max` as the
//! largest exponent (on real parts, so it is a constant for every dual direction) makes every term
//! at most 1 and one term exactly 1: the denominator is >= 1 and nothing underflows to 0/0, even at
//! |z| = 1e3 where every plain membership is exp(-2.5e5) = 0. Σ φ_l = 1 and φᵀφ <= 1 by construction.
//!
//! Everything is generic over [`Real`] so that the same code gives values, Jacobian columns and the
//! nested derivatives of the backstepping chain. Inputs are passed as a closure `z(q)` so that the
//! caller picks them out of whatever holds the state (the law's `Vars` or the flat state vector), and
//! nothing is allocated: the basis is produced in two passes, recomputing the exponents rather than
//! storing them.

use super::scalar::Real;
use crate::ParamError;

/// The rule base of one fuzzy logic system: N rules over `n_inputs` inputs, with a centre and a width
/// per (rule, input).
#[derive(Debug, Clone, PartialEq)]
pub struct Fls {
    n_inputs: usize,
    n_rules: usize,
    /// Rule-major: `centers[l * n_inputs + q]` is c_{l,q}.
    centers: Vec<f64>,
    /// Rule-major reciprocals 1 / w_{l,q}.
    inv_widths: Vec<f64>,
}

impl Fls {
    /// A rule base from rule-major centres and widths (`centers[l * n_inputs + q]`). Refuses empty
    /// or mis-sized tables, non-finite centres and non-positive or non-finite widths (the error names
    /// the field `fls`; `fuzzloop_controller::config` checks with precise field names before it gets
    /// here).
    pub fn new(n_inputs: usize, centers: Vec<f64>, widths: Vec<f64>) -> Result<Self, ParamError> {
        if n_inputs == 0 || centers.is_empty() || !centers.len().is_multiple_of(n_inputs) {
            return Err(ParamError::new(
                "fls",
                format!(
                    "need at least one input and one rule; got {n_inputs} inputs and {} centres",
                    centers.len()
                ),
            ));
        }
        if widths.len() != centers.len() {
            return Err(ParamError::new(
                "fls",
                format!(
                    "{} widths for {} centres: they must have the same shape",
                    widths.len(),
                    centers.len()
                ),
            ));
        }
        if let Some(c) = centers.iter().find(|c| !c.is_finite()) {
            return Err(ParamError::new("fls", format!("centre {c} is not finite")));
        }
        if let Some(w) = widths.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            return Err(ParamError::new(
                "fls",
                format!("width {w} must be finite and > 0"),
            ));
        }
        let n_rules = centers.len() / n_inputs;
        Ok(Fls {
            n_inputs,
            n_rules,
            centers,
            inv_widths: widths.iter().map(|w| 1.0 / w).collect(),
        })
    }

    /// The number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// The number of rules N (= the length of θ).
    pub fn n_rules(&self) -> usize {
        self.n_rules
    }

    /// The centre c_{l,q}.
    pub fn center(&self, l: usize, q: usize) -> f64 {
        self.centers[l * self.n_inputs + q]
    }

    /// The width w_{l,q}.
    pub fn width(&self, l: usize, q: usize) -> f64 {
        1.0 / self.inv_widths[l * self.n_inputs + q]
    }

    /// e_l(z) = -Σ_q (z_q - c_{l,q})² / w_{l,q} (log of the rule's firing strength).
    #[inline]
    fn exponent<D: Real>(&self, l: usize, z: &impl Fn(usize) -> D) -> D {
        let base = l * self.n_inputs;
        let mut e = D::zero();
        for q in 0..self.n_inputs {
            let d = z(q) - self.centers[base + q];
            e -= d * d * self.inv_widths[base + q];
        }
        e
    }

    /// The largest exponent over the rules, on real parts; `-inf` only if an input is not finite.
    #[inline]
    fn max_exponent_re<D: Real>(&self, z: &impl Fn(usize) -> D) -> f64 {
        let mut emax = f64::NEG_INFINITY;
        for l in 0..self.n_rules {
            let base = l * self.n_inputs;
            let mut e = 0.0;
            for q in 0..self.n_inputs {
                let d = z(q).re() - self.centers[base + q];
                e -= d * d * self.inv_widths[base + q];
            }
            if e > emax {
                emax = e;
            }
        }
        // A NaN input makes every e NaN and emax stays -inf; return NaN so the result is NaN (and the
        // controller reports a non-finite state) instead of a silently wrong number.
        if emax == f64::NEG_INFINITY {
            f64::NAN
        } else {
            emax
        }
    }

    /// Calls `out(l, φ_l(z))` for every rule l, in order (eq. 16). Two passes over the rules; no
    /// storage.
    #[inline]
    pub fn basis<D: Real>(&self, z: impl Fn(usize) -> D, mut out: impl FnMut(usize, D)) {
        let emax = self.max_exponent_re(&z);
        let mut sum = D::zero();
        for l in 0..self.n_rules {
            sum += (self.exponent(l, &z) - emax).exp();
        }
        let inv = sum.recip();
        for l in 0..self.n_rules {
            out(l, (self.exponent(l, &z) - emax).exp() * inv);
        }
    }

    /// f̂(z | θ) = θᵀ φ(z) (eq. 15), with θ_l given by `theta(l)`. One pass, no division per rule.
    #[inline]
    pub fn eval<D: Real>(&self, z: impl Fn(usize) -> D, theta: impl Fn(usize) -> D) -> D {
        let emax = self.max_exponent_re(&z);
        let mut num = D::zero();
        let mut den = D::zero();
        for l in 0..self.n_rules {
            let p = (self.exponent(l, &z) - emax).exp();
            num += theta(l) * p;
            den += p;
        }
        num / den
    }

    /// θᵀφ(z) and the whole basis at once: writes φ_l into `phi[l]` and returns Σ θ_l φ_l.
    #[inline]
    pub fn eval_with_basis<D: Real>(
        &self,
        z: impl Fn(usize) -> D,
        theta: impl Fn(usize) -> D,
        mut phi: impl FnMut(usize, D),
    ) -> D {
        let mut acc = D::zero();
        self.basis(z, |l, p| {
            acc += theta(l) * p;
            phi(l, p);
        });
        acc
    }

    /// φ(z) into a slice, for plain f64 inputs (tests, tools). `phi.len()` must be N; a shorter slice
    /// receives the first rules only.
    pub fn basis_f64(&self, z: &[f64], phi: &mut [f64]) {
        self.basis(
            |q| z.get(q).copied().unwrap_or(f64::NAN),
            |l, p| {
                if let Some(slot) = phi.get_mut(l) {
                    *slot = p;
                }
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::Dual64;

    fn paper_fls(n_inputs: usize, w: f64) -> Fls {
        // Five rules, the same centre 3 - l on every input (spec §6).
        let mut c = Vec::new();
        for l in 1..=5 {
            for _ in 0..n_inputs {
                c.push(3.0 - l as f64);
            }
        }
        let n = c.len();
        Fls::new(n_inputs, c, vec![w; n]).unwrap()
    }

    #[test]
    fn basis_sums_to_one_and_is_a_probability_vector() {
        let f = paper_fls(4, 4.0);
        let mut phi = [0.0; 5];
        for z in [
            [0.0, 0.0, 0.0, 0.0],
            [0.3, -1.2, 2.5, 7.0],
            [1e3, -1e3, 1e3, -1e3],
            [-1e3, -1e3, -1e3, -1e3],
            [5e2, 1e-9, -3.0, 40.0],
        ] {
            f.basis_f64(&z, &mut phi);
            let s: f64 = phi.iter().sum();
            assert!((s - 1.0).abs() < 1e-14, "{z:?}: Σφ = {s}");
            assert!(phi.iter().all(|p| p.is_finite() && *p >= 0.0 && *p <= 1.0));
            assert!(phi.iter().map(|p| p * p).sum::<f64>() <= 1.0 + 1e-15);
        }
    }

    #[test]
    fn no_nan_at_extreme_inputs_in_value_or_derivative() {
        let f = paper_fls(1, 4.0);
        for z in [1e3, -1e3, 1e6, -1e6] {
            let mut s = Dual64::from_re(0.0);
            f.basis(
                |_| Dual64::new(z, 1.0),
                |_, p| {
                    assert!(p.re.is_finite() && p.eps.is_finite(), "z = {z}: {p}");
                    s += p;
                },
            );
            assert!((s.re - 1.0).abs() < 1e-14);
            assert!(s.eps.abs() < 1e-9, "d(Σφ)/dz = {}", s.eps);
            let v = f.eval(|_| Dual64::new(z, 1.0), |l| Dual64::from_re(l as f64));
            assert!(v.re.is_finite() && v.eps.is_finite());
        }
        // At z = +1e3 the rule with the largest centre (2) takes all the weight.
        let mut phi = [0.0; 5];
        f.basis_f64(&[1e3], &mut phi);
        assert_eq!(phi[0], 1.0);
    }

    #[test]
    fn single_input_derivative_matches_the_closed_form() {
        // ∂φ_l/∂z = φ_l (g_l - Σ_k φ_k g_k), g_l = -2 (z - c_l)/w (spec §5).
        let f = paper_fls(1, 4.0);
        for z in [-2.7, -0.4, 0.0, 0.9, 3.3] {
            let mut phi = [0.0; 5];
            f.basis_f64(&[z], &mut phi);
            let g: Vec<f64> = (0..5).map(|l| -2.0 * (z - f.center(l, 0)) / 4.0).collect();
            let mean: f64 = (0..5).map(|l| phi[l] * g[l]).sum();
            f.basis(
                |_| Dual64::new(z, 1.0),
                |l, p| {
                    let want = phi[l] * (g[l] - mean);
                    assert!((p.eps - want).abs() < 1e-14, "l = {l}, z = {z}");
                },
            );
        }
    }

    #[test]
    fn eval_equals_theta_dot_basis() {
        let f = paper_fls(2, 2.0);
        let theta = [0.5, -1.0, 2.0, 0.25, 3.0];
        let z = [0.7, -1.3];
        let mut phi = [0.0; 5];
        f.basis_f64(&z, &mut phi);
        let want: f64 = (0..5).map(|l| theta[l] * phi[l]).sum();
        let got = f.eval(|q| z[q], |l| theta[l]);
        assert!((got - want).abs() < 1e-14);
        let mut phi2 = [0.0; 5];
        let got2 = f.eval_with_basis(|q| z[q], |l| theta[l], |l, p| phi2[l] = p);
        assert!((got2 - want).abs() < 1e-14);
        assert_eq!(phi, phi2);
    }

    #[test]
    fn nan_input_gives_nan_not_a_number() {
        let f = paper_fls(1, 4.0);
        let v = f.eval(|_| f64::NAN, |_| 1.0);
        assert!(v.is_nan());
    }

    #[test]
    fn refuses_bad_tables() {
        assert!(Fls::new(0, vec![1.0], vec![1.0]).is_err());
        assert!(Fls::new(2, vec![1.0, 2.0, 3.0], vec![1.0; 3]).is_err());
        assert!(Fls::new(1, vec![1.0, 2.0], vec![1.0]).is_err());
        assert!(Fls::new(1, vec![1.0], vec![0.0]).is_err());
        assert!(Fls::new(1, vec![f64::NAN], vec![1.0]).is_err());
    }
}
