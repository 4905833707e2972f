//! The number type the law is written in, and the two helpers every level needs.
//!
//! The law (`law.rs`), the fuzzy basis (`fls.rs`) and the reference (`reference.rs`) are generic over
//! one scalar trait, [`Real`]: plain `f64` for the cheap evaluation, `num_dual::Dual64` for one column
//! of the Rosenbrock Jacobian, and nested two-direction duals [`Tan2`] inside the backstepping chain
//! (spec §4: one level of nesting per step, so that α_{i,j} can carry exact derivatives of α_{i,j-1}).
//!
//! [`tanh_stable`] exists because num-dual computes `tanh` as `sinh / cosh`, whose derivative part
//! overflows to NaN once |x| > ~355 (cosh² > f64::MAX). With ς = 0.01 that is |χ_{i,1}| > 3.55, which
//! Example 2 reaches at t = 0 (y_{2,r}(0) = 4).

use nalgebra::{Const, SVector};
use num_dual::{Derivative, DualNum, DualVec};

/// The scalar the law is generic over: f64 or any (nested) dual number over f64.
pub trait Real: DualNum<Primitive = f64> + Copy + nalgebra::Scalar {}

impl<T: DualNum<Primitive = f64> + Copy + nalgebra::Scalar> Real for T {}

/// A first-order dual number with two directions over `D`: the real part, the derivative along the
/// known vector field F (direction 0) and the derivative along y (direction 1). See `law.rs`.
pub type Tan2<D> = DualVec<D, Const<2>>;

/// `x + d0·ε₀ + d1·ε₁`.
#[inline]
pub fn lift<D: Real>(x: D, d0: D, d1: D) -> Tan2<D> {
    DualVec::new(x, Derivative::some(SVector::from([d0, d1])))
}

/// `(re, ∂₀, ∂₁)` of a [`Tan2`].
#[inline]
pub fn parts<D: Real>(e: &Tan2<D>) -> (D, D, D) {
    match &e.eps.0 {
        Some(m) => (e.re, m[0], m[1]),
        None => (e.re, D::zero(), D::zero()),
    }
}

/// `tanh(x)` for any scalar, written with `exp_m1` of a non-positive argument only, so that neither the
/// value nor any derivative part overflows for large |x| (the derivatives decay like e^{-2|x|}).
#[inline]
pub fn tanh_stable<D: Real>(x: D) -> D {
    // tanh(x) = -expm1(-2x) / (2 + expm1(-2x)) for x >= 0, and the mirror image below; expm1 keeps
    // full relative accuracy near 0.
    if x.re() >= 0.0 {
        let e = (x * -2.0).exp_m1();
        -e / (e + 2.0)
    } else {
        let e = (x * 2.0).exp_m1();
        e / (e + 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::Dual64;

    #[test]
    fn tanh_matches_std_and_has_finite_derivatives_far_out() {
        for &x in &[
            -800.0, -400.0, -20.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 3.0, 30.0, 400.0, 800.0,
        ] {
            let d = tanh_stable(Dual64::new(x, 1.0));
            let t = f64::tanh(x);
            assert!((d.re - t).abs() <= 1e-15 * (1.0 + t.abs()), "x = {x}");
            let s = 1.0 - t * t;
            assert!(d.eps.is_finite(), "x = {x}");
            assert!(
                (d.eps - s).abs() <= 1e-14 * (1.0 + s.abs()),
                "x = {x}: {} vs {s}",
                d.eps
            );
        }
    }
}
