//! The classical fourth-order Runge–Kutta method with a fixed step and scratch allocated once.

/// Fixed-step RK4 for dx/dt = f(t, x) on a state of fixed length. The four stage vectors and the
/// stage argument are allocated by [`Rk4::new`]; [`Rk4::step`] allocates nothing.
#[derive(Debug, Clone)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
}

impl Rk4 {
    /// Scratch for a state of `n` entries.
    pub fn new(n: usize) -> Self {
        Rk4 {
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            tmp: vec![0.0; n],
        }
    }

    /// The state length this scratch is for.
    pub fn len(&self) -> usize {
        self.tmp.len()
    }

    /// True for a zero-length state.
    pub fn is_empty(&self) -> bool {
        self.tmp.is_empty()
    }

    /// Advances `x` from t to t + h by one RK4 step; `f(t, x, dx)` writes the derivative.
    ///
    /// # Panics
    /// If `x.len()` differs from [`Rk4::len`].
    #[inline]
    pub fn step<F>(&mut self, mut f: F, t: f64, h: f64, x: &mut [f64])
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        assert_eq!(
            x.len(),
            self.tmp.len(),
            "RK4 scratch is for another state length"
        );
        let n = x.len();
        f(t, x, &mut self.k1);
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * h * self.k1[i];
        }
        f(t + 0.5 * h, &self.tmp, &mut self.k2);
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * h * self.k2[i];
        }
        f(t + 0.5 * h, &self.tmp, &mut self.k3);
        for i in 0..n {
            self.tmp[i] = x[i] + h * self.k3[i];
        }
        f(t + h, &self.tmp, &mut self.k4);
        for i in 0..n {
            x[i] += h / 6.0 * (self.k1[i] + 2.0 * self.k2[i] + 2.0 * self.k3[i] + self.k4[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integrates x'' = -x + cos(2t) with nonlinear, time-dependent parts: a known ODE with the
    /// closed form x(t) = (4/3) cos t + sin t - (1/3) cos 2t for x(0) = 1, x'(0) = 1.
    fn error_at_1(steps: usize) -> f64 {
        let exact = |t: f64| (4.0 / 3.0) * t.cos() + t.sin() - (1.0 / 3.0) * (2.0 * t).cos();
        let mut rk = Rk4::new(2);
        let mut x = [1.0, 1.0];
        let h = 2.0 / steps as f64;
        for k in 0..steps {
            rk.step(
                |t, x, dx| {
                    dx[0] = x[1];
                    dx[1] = -x[0] + (2.0 * t).cos();
                },
                k as f64 * h,
                h,
                &mut x,
            );
        }
        (x[0] - exact(2.0)).abs()
    }

    #[test]
    fn convergence_order_is_four() {
        // Halving h divides the error by ~2^4 = 16. Fit the order by least squares on log-log.
        let ns = [20usize, 40, 80, 160, 320];
        let errs: Vec<f64> = ns.iter().map(|&n| error_at_1(n)).collect();
        for w in errs.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (14.0..18.0).contains(&ratio),
                "ratio {ratio}, errors {errs:?}"
            );
        }
        let xs: Vec<f64> = ns.iter().map(|&n| (1.0 / n as f64).ln()).collect();
        let ys: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
        let mx = xs.iter().sum::<f64>() / xs.len() as f64;
        let my = ys.iter().sum::<f64>() / ys.len() as f64;
        let slope = xs
            .iter()
            .zip(&ys)
            .map(|(x, y)| (x - mx) * (y - my))
            .sum::<f64>()
            / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
        assert!((slope - 4.0).abs() < 0.1, "fitted order {slope}");
    }

    #[test]
    fn exact_for_cubics_in_t() {
        // For x' = g(t), one RK4 step is Simpson's rule, which is exact for cubics: x(2) = 2^4.
        let mut rk = Rk4::new(1);
        let mut x = [0.0];
        rk.step(|t, _x, dx| dx[0] = 4.0 * t * t * t, 0.0, 2.0, &mut x);
        assert!((x[0] - 16.0).abs() < 1e-12);
    }
}
