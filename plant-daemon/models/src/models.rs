//! The built-in plant models: the paper's two examples (section V, spec §6) and a third-order system.
//!
//! Each model's equations are complete: they already contain both the unknown functions f_{i,j} and
//! the disturbances d_{i,j} of eq. (1). The dead zones are not part of the model; they come from the
//! config (`[[plant.dead_zone]]`) and are applied by [`super::PlantSim`].

use super::Plant;

/// The names [`builtin`] knows.
pub const BUILTIN_MODELS: [&str; 3] = ["example1", "example2", "example3"];

/// A built-in model by name, or `None` for an unknown name (see [`BUILTIN_MODELS`]).
pub fn builtin(model: &str) -> Option<Box<dyn Plant>> {
    match model {
        "example1" => Some(Box::new(Example1)),
        "example2" => Some(Box::new(Example2::default())),
        "example3" => Some(Box::new(Example3)),
        _ => None,
    }
}

/// Example 1 of the paper (n = 2, m = 2):
///
/// ```text
/// x'_11 = x_11²/2 + x_12 + sin(x_11 x_12)
/// x'_12 = x_11 x_12 + u_1 + cos(x_11 x_12 x_22)
/// x'_21 = -x_21 sin²(x_21) + x_22 + sin(x_22) / (10 + 0.1 cos(x_12))
/// x'_22 = x_22 x_11 sin(x_12) + u_2 + sin(x_11 x_12 x_21 x_22)
/// ```
///
/// The disturbances are d_11 = sin(x_11 x_12), d_12 = cos(x_11 x_12 x_22),
/// d_21 = sin(x_22)/(10 + 0.1 cos x_12), d_22 = sin(x_11 x_12 x_21 x_22).
#[derive(Debug, Clone, Copy, Default)]
pub struct Example1;

impl Plant for Example1 {
    fn name(&self) -> &str {
        "example1"
    }

    fn orders(&self) -> &[usize] {
        &[2, 2]
    }

    fn derivative(&self, _t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let (x11, x12, x21, x22) = (x[0], x[1], x[2], x[3]);
        let s21 = x21.sin();
        dx[0] = 0.5 * x11 * x11 + x12 + (x11 * x12).sin();
        dx[1] = x11 * x12 + u[0] + (x11 * x12 * x22).cos();
        dx[2] = -x21 * s21 * s21 + x22 + x22.sin() / (10.0 + 0.1 * x12.cos());
        dx[3] = x22 * x11 * x12.sin() + u[1] + (x11 * x12 * x21 * x22).sin();
    }
}

/// Example 2 of the paper: two inverted pendulums coupled by a spring (n = 2, m = 2).
///
/// ```text
/// x'_11 = x_12
/// x'_12 = (m_1 g r/J_1 - k r²/(4 J_1)) sin(x_11) + k r (l - b)/(2 J_1) + u_1/J_1 + k r²/(4 J_1) sin(x_21)
/// x'_21 = x_22
/// x'_22 = (m_2 g r/J_2 - k r²/(4 J_2)) sin(x_21) + k r (l - b)/(2 J_2) + u_2/J_2 + k r²/(4 J_2) sin(x_12)
/// ```
///
/// With the paper's parameters this is 1.937 sin x_11 + 0.05 + u_1 + 0.025 sin x_21, and likewise.
///
/// Note: the last term of x'_22 is sin(x_12), as printed in the paper. The physical coupling would be
/// sin(x_11); both give the same figures to 3 digits (spec §6). We follow the paper.
#[derive(Debug, Clone, Copy)]
pub struct Example2 {
    /// Pendulum masses m_1, m_2 (kg).
    pub mass: [f64; 2],
    /// Moments of inertia J_1, J_2.
    pub inertia: [f64; 2],
    /// Spring constant k (N/m).
    pub spring: f64,
    /// Pendulum height r (m).
    pub r: f64,
    /// Natural length of the spring l (m).
    pub l: f64,
    /// Distance between the pendulum hinges b (m).
    pub b: f64,
    /// Gravity g (m/s²).
    pub g: f64,
}

impl Default for Example2 {
    /// The paper's parameters: m = 2 kg, J = 1, k = 10 N/m, r = 0.1 m, l = 0.5 m, b = 0.4 m, g = 9.81.
    fn default() -> Self {
        Example2 {
            mass: [2.0, 2.0],
            inertia: [1.0, 1.0],
            spring: 10.0,
            r: 0.1,
            l: 0.5,
            b: 0.4,
            g: 9.81,
        }
    }
}

impl Example2 {
    /// The coefficients (a_i, c_i, e_i, 1/J_i) of
    /// x'_{i,2} = a_i sin(x_{i,1}) + c_i + u_i / J_i + e_i sin(coupling).
    pub fn coefficients(&self, i: usize) -> (f64, f64, f64, f64) {
        let j = self.inertia[i];
        let (k, r) = (self.spring, self.r);
        let a = self.mass[i] * self.g * r / j - k * r * r / (4.0 * j);
        let c = k * r * (self.l - self.b) / (2.0 * j);
        let e = k * r * r / (4.0 * j);
        (a, c, e, 1.0 / j)
    }
}

impl Plant for Example2 {
    fn name(&self) -> &str {
        "example2"
    }

    fn orders(&self) -> &[usize] {
        &[2, 2]
    }

    fn derivative(&self, _t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let (x11, x12, x21, x22) = (x[0], x[1], x[2], x[3]);
        let (a1, c1, e1, inv_j1) = self.coefficients(0);
        let (a2, c2, e2, inv_j2) = self.coefficients(1);
        dx[0] = x12;
        dx[1] = a1 * x11.sin() + c1 + u[0] * inv_j1 + e1 * x21.sin();
        dx[2] = x22;
        // sin(x_12) as printed in the paper (physically sin(x_11)); see the type's doc.
        dx[3] = a2 * x21.sin() + c2 + u[1] * inv_j2 + e2 * x12.sin();
    }
}

/// Example 3: a third-order single-input system of the paper's class (n = 1, m = 3), used to
/// exercise the general (m_i >= 3) controller:
///
/// ```text
/// x'_1 = 0.2 sin(x_1) + x_2 + 0.1 sin(x_1 x_2)
/// x'_2 = 0.5 x_1 cos(x_2) + x_3 + 0.1 cos(x_1 x_3)
/// x'_3 = 0.2 x_1 x_2 x_3 / (1 + x_3²) + u + 0.1 sin(x_1 x_2 x_3)
/// ```
///
/// f_1 depends on x_1 only, f_2 on (x_1, x_2) only, as eq. (1) requires (the 0.1 terms are the
/// bounded disturbances d_j(x)).
#[derive(Debug, Clone, Copy, Default)]
pub struct Example3;

impl Plant for Example3 {
    fn name(&self) -> &str {
        "example3"
    }

    fn orders(&self) -> &[usize] {
        &[3]
    }

    fn derivative(&self, _t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let (x1, x2, x3) = (x[0], x[1], x[2]);
        dx[0] = 0.2 * x1.sin() + x2 + 0.1 * (x1 * x2).sin();
        dx[1] = 0.5 * x1 * x2.cos() + x3 + 0.1 * (x1 * x3).cos();
        dx[2] = 0.2 * x1 * x2 * x3 / (1.0 + x3 * x3) + u[0] + 0.1 * (x1 * x2 * x3).sin();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_resolves_with_its_dimensions() {
        for name in BUILTIN_MODELS {
            let p = builtin(name).unwrap();
            assert_eq!(p.name(), name);
        }
        assert!(builtin("example4").is_none());
        let e3 = builtin("example3").unwrap();
        assert_eq!((e3.state_len(), e3.n_inputs()), (3, 1));
        let e1 = builtin("example1").unwrap();
        assert_eq!((e1.state_len(), e1.n_inputs()), (4, 2));
        let mut y = [0.0; 2];
        e1.output(&[1.0, 2.0, 3.0, 4.0], &mut y);
        assert_eq!(y, [1.0, 3.0]);
    }

    #[test]
    fn example2_constants_match_the_spec() {
        let (a, c, e, inv_j) = Example2::default().coefficients(0);
        assert!((a - 1.937).abs() < 1e-12, "{a}");
        assert!((c - 0.05).abs() < 1e-12, "{c}");
        assert!((e - 0.025).abs() < 1e-12, "{e}");
        assert_eq!(inv_j, 1.0);
    }

    #[test]
    fn example1_vector_field_at_a_point() {
        let x = [0.2, 0.3, 0.1, 0.1];
        let u = [0.5, -0.25];
        let mut dx = [0.0; 4];
        Example1.derivative(0.0, &x, &u, &mut dx);
        let expect = [
            0.02 + 0.3 + (0.06f64).sin(),
            0.06 + 0.5 + (0.006f64).cos(),
            -0.1 * 0.1f64.sin().powi(2) + 0.1 + 0.1f64.sin() / (10.0 + 0.1 * 0.3f64.cos()),
            0.1 * 0.2 * 0.3f64.sin() - 0.25 + (0.0006f64).sin(),
        ];
        for (a, b) in dx.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15, "{dx:?} vs {expect:?}");
        }
    }

    #[test]
    fn example3_vector_field_at_a_point() {
        let x = [0.5, -0.4, 0.3];
        let mut dx = [0.0; 3];
        Example3.derivative(0.0, &x, &[2.0], &mut dx);
        let expect = [
            0.2 * 0.5f64.sin() - 0.4 + 0.1 * (-0.2f64).sin(),
            0.25 * (-0.4f64).cos() + 0.3 + 0.1 * (0.15f64).cos(),
            0.2 * (-0.06) / 1.09 + 2.0 + 0.1 * (-0.06f64).sin(),
        ];
        for (a, b) in dx.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15, "{dx:?} vs {expect:?}");
        }
    }
}
