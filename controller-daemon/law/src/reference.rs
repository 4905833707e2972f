//! Reference signals y_{i,r}(t) with exact derivatives (spec §4: the chain needs y_r^(k) up to
//! k = m_i, and the Rosenbrock scheme's ∂f/∂t one order more).
//!
//! A reference is a constant plus a sum of sinusoids, `y_r(t) = offset + Σ A sin(ω t + φ)`, so
//! `y_r^(k)(t) = Σ A ω^k sin(ω t + φ + kπ/2)` for k >= 1, exact to rounding for every k. The time may
//! be a dual number: then every derivative order carries its own time derivative (the next order),
//! which is how the Rosenbrock scheme gets the ∂f/∂t column.

use super::scalar::Real;

/// One sinusoid A sin(ω t + φ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sine {
    /// A.
    pub amplitude: f64,
    /// ω in rad/s.
    pub omega: f64,
    /// φ in rad.
    pub phase: f64,
}

/// y_r(t) = offset + Σ A sin(ω t + φ).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RefSignal {
    /// The constant part.
    pub offset: f64,
    /// The sinusoids (may be empty: a constant reference).
    pub sines: Vec<Sine>,
}

impl RefSignal {
    /// Writes y_r^(k)(t) into `out[k]` for k = 0..out.len(). No allocation.
    #[inline]
    pub fn derivatives<D: Real>(&self, t: D, out: &mut [D]) {
        for o in out.iter_mut() {
            *o = D::zero();
        }
        if let Some(o) = out.first_mut() {
            *o = D::from(self.offset);
        }
        for s in &self.sines {
            let (sn, cs) = (t * s.omega + s.phase).sin_cos();
            let mut scale = s.amplitude;
            for (k, o) in out.iter_mut().enumerate() {
                // d^k/dt^k sin(x) cycles sin, cos, -sin, -cos.
                let term = match k % 4 {
                    0 => sn,
                    1 => cs,
                    2 => -sn,
                    _ => -cs,
                };
                *o += term * scale;
                scale *= s.omega;
            }
        }
    }

    /// y_r(t).
    pub fn value(&self, t: f64) -> f64 {
        let mut v = [0.0];
        self.derivatives(t, &mut v);
        v[0]
    }
}

/// The references of all outputs, one per subsystem.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reference {
    /// y_{i,r}, i = 1..n.
    pub outputs: Vec<RefSignal>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::Dual64;

    fn ex2_y1() -> RefSignal {
        // y_{1,r} = 5 sin t + 2 sin(0.5 t) (Example 2).
        RefSignal {
            offset: 0.0,
            sines: vec![
                Sine {
                    amplitude: 5.0,
                    omega: 1.0,
                    phase: 0.0,
                },
                Sine {
                    amplitude: 2.0,
                    omega: 0.5,
                    phase: 0.0,
                },
            ],
        }
    }

    #[test]
    fn closed_form_derivatives() {
        let r = ex2_y1();
        let t: f64 = 0.73;
        let mut d = [0.0; 6];
        r.derivatives(t, &mut d);
        let want = [
            5.0 * t.sin() + 2.0 * (0.5 * t).sin(),
            5.0 * t.cos() + 1.0 * (0.5 * t).cos(),
            -5.0 * t.sin() - 0.5 * (0.5 * t).sin(),
            -5.0 * t.cos() - 0.25 * (0.5 * t).cos(),
            5.0 * t.sin() + 0.125 * (0.5 * t).sin(),
            5.0 * t.cos() + 0.0625 * (0.5 * t).cos(),
        ];
        for k in 0..6 {
            assert!((d[k] - want[k]).abs() < 1e-14, "k = {k}");
        }
    }

    #[test]
    fn dual_time_gives_the_next_order() {
        let r = RefSignal {
            offset: 1.5,
            sines: vec![
                Sine {
                    amplitude: 3.0,
                    omega: 2.0,
                    phase: std::f64::consts::FRAC_PI_2,
                },
                Sine {
                    amplitude: 1.0,
                    omega: 1.0,
                    phase: 0.3,
                },
            ],
        };
        let t: f64 = 2.1;
        let mut d = [0.0; 6];
        r.derivatives(t, &mut d);
        let mut dd = [Dual64::from(0.0); 5];
        r.derivatives(Dual64::new(t, 1.0), &mut dd);
        for k in 0..5 {
            assert!((dd[k].re - d[k]).abs() < 1e-14);
            assert!((dd[k].eps - d[k + 1]).abs() < 1e-13, "k = {k}");
        }
        assert!((r.value(0.0) - (1.5 + 3.0 + 0.3f64.sin())).abs() < 1e-14);
    }
}
