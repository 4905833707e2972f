//! [`PlantSim`]: a plant model with its state and dead zones, advanced one control period at a time.

use crate::{DeadZone, ParamError, Plant, Rk4, finite};

/// A simulated plant: a [`Plant`] model, its state x, one [`DeadZone`] per input and RK4 scratch.
///
/// Everything is allocated by [`PlantSim::new`]; [`PlantSim::advance`], [`PlantSim::output`] and
/// [`PlantSim::reset`] allocate nothing.
pub struct PlantSim {
    model: Box<dyn Plant>,
    x0: Vec<f64>,
    x: Vec<f64>,
    dead_zones: Vec<DeadZone>,
    substeps: usize,
    /// u = DZ(v) held over the current period.
    u: Vec<f64>,
    rk4: Rk4,
}

impl std::fmt::Debug for PlantSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantSim")
            .field("model", &self.model.name())
            .field("orders", &self.model.orders())
            .field("x0", &self.x0)
            .field("x", &self.x)
            .field("dead_zones", &self.dead_zones)
            .field("substeps", &self.substeps)
            .finish()
    }
}

impl PlantSim {
    /// A plant at x(0) = `x0`. Checks that `x0` has [`Plant::state_len`] finite entries, that there is
    /// one dead zone per input with m_r, m_l > 0 and b_r, b_l >= 0 (all finite), and that
    /// `substeps >= 1`. Errors name the `[plant]` field (`plant.x0[2]`, `plant.dead_zone[1].m_r`).
    pub fn new(
        model: Box<dyn Plant>,
        x0: Vec<f64>,
        dead_zones: Vec<DeadZone>,
        substeps: usize,
    ) -> Result<Self, ParamError> {
        let orders = model.orders();
        if orders.is_empty() || orders.contains(&0) {
            return Err(ParamError::new(
                "plant.model",
                format!(
                    "model `{}` has subsystem orders {orders:?}; it needs at least one subsystem, each of order >= 1",
                    model.name()
                ),
            ));
        }
        let n = model.state_len();
        if x0.len() != n {
            return Err(ParamError::new(
                "plant.x0",
                format!(
                    "model `{}` has {n} states (orders {orders:?}), but x0 has {} entries",
                    model.name(),
                    x0.len()
                ),
            ));
        }
        for (k, &v) in x0.iter().enumerate() {
            finite(&format!("plant.x0[{k}]"), v)?;
        }
        let n_inputs = model.n_inputs();
        if dead_zones.len() != n_inputs {
            return Err(ParamError::new(
                "plant.dead_zone",
                format!(
                    "model `{}` has {n_inputs} inputs, so it needs {n_inputs} [[plant.dead_zone]] entries, got {}",
                    model.name(),
                    dead_zones.len()
                ),
            ));
        }
        let dead_zones = dead_zones
            .iter()
            .enumerate()
            .map(|(i, d)| d.check(&format!("plant.dead_zone[{i}]")))
            .collect::<Result<Vec<_>, _>>()?;
        if substeps == 0 {
            return Err(ParamError::new("plant.substeps", "must be >= 1, got 0"));
        }
        Ok(PlantSim {
            x: x0.clone(),
            x0,
            dead_zones,
            substeps,
            u: vec![0.0; n_inputs],
            rk4: Rk4::new(n),
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &dyn Plant {
        self.model.as_ref()
    }

    /// The subsystem orders m_i.
    pub fn orders(&self) -> &[usize] {
        self.model.orders()
    }

    /// The dead zones, one per input.
    pub fn dead_zones(&self) -> &[DeadZone] {
        &self.dead_zones
    }

    /// RK4 substeps per period.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The initial state x(0).
    pub fn x0(&self) -> &[f64] {
        &self.x0
    }

    /// Writes the outputs y_i = x_{i,1} of the current state; `y` has [`PlantSim::n_inputs`] entries.
    pub fn output(&self, y: &mut [f64]) {
        self.model.output(&self.x, y);
    }

    /// The current true state x.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// Replaces the current state (for tests and fault injection).
    ///
    /// # Panics
    /// If `x` has the wrong length.
    pub fn set_state(&mut self, x: &[f64]) {
        self.x.copy_from_slice(x);
    }

    /// The state names in layout order: `x11`, `x12`, ..., `x21`, ...
    pub fn state_names(&self) -> Vec<String> {
        let mut names = Vec::with_capacity(self.x.len());
        for (i, &m) in self.model.orders().iter().enumerate() {
            for j in 0..m {
                names.push(format!("x{}{}", i + 1, j + 1));
            }
        }
        names
    }

    /// The number of inputs (= outputs = subsystems).
    pub fn n_inputs(&self) -> usize {
        self.u.len()
    }

    /// The length of the state vector.
    pub fn state_len(&self) -> usize {
        self.x.len()
    }

    /// Advances the plant over one period [t_k, t_k + period] with the command `v` held (zero-order
    /// hold): u = DZ(v) (eq. 2) is applied throughout, and the model is integrated by RK4 in
    /// [`PlantSim::substeps`] equal steps. Writes the applied u into `u`. Allocates nothing.
    ///
    /// # Panics
    /// If `v` or `u` does not have [`PlantSim::n_inputs`] entries.
    pub fn advance(&mut self, t_k: f64, period: f64, v: &[f64], u: &mut [f64]) {
        assert_eq!(v.len(), self.u.len(), "v has the wrong number of inputs");
        for ((ui, &vi), dz) in self.u.iter_mut().zip(v).zip(&self.dead_zones) {
            *ui = dz.apply(vi);
        }
        u.copy_from_slice(&self.u);
        let h = period / self.substeps as f64;
        let PlantSim {
            model,
            x,
            u: held,
            rk4,
            ..
        } = self;
        for s in 0..self.substeps {
            let t = t_k + s as f64 * h;
            rk4.step(|t, x, dx| model.derivative(t, x, held, dx), t, h, x);
        }
    }

    /// Returns to x(0).
    pub fn reset(&mut self) {
        self.x.copy_from_slice(&self.x0);
        self.u.fill(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Example1;

    fn example1() -> PlantSim {
        PlantSim::new(
            Box::new(Example1),
            vec![0.2, 0.3, 0.1, 0.1],
            vec![
                DeadZone {
                    m_r: 2.0,
                    m_l: 1.0,
                    b_r: 1.0,
                    b_l: 1.0,
                },
                DeadZone {
                    m_r: 1.5,
                    m_l: 1.0,
                    b_r: 1.0,
                    b_l: 2.0,
                },
            ],
            10,
        )
        .unwrap()
    }

    #[test]
    fn names_outputs_and_reset() {
        let mut p = example1();
        assert_eq!(p.state_names(), ["x11", "x12", "x21", "x22"]);
        let mut y = [0.0; 2];
        p.output(&mut y);
        assert_eq!(y, [0.2, 0.1]);
        let mut u = [0.0; 2];
        p.advance(0.0, 1e-3, &[3.0, -4.0], &mut u);
        assert_eq!(u, [4.0, -2.0]);
        assert_ne!(p.state(), &[0.2, 0.3, 0.1, 0.1]);
        p.reset();
        assert_eq!(p.state(), &[0.2, 0.3, 0.1, 0.1]);
    }

    #[test]
    fn substeps_converge_at_order_four() {
        // 1 s of Example 1 at a 50 ms period (coarse, so that the error is far above rounding), with
        // the command held per period: the state error against 128 substeps falls by ~16 each time
        // the substep count doubles.
        let run = |substeps: usize| {
            let mut p = example1();
            p.substeps = substeps;
            let mut u = [0.0; 2];
            for k in 0..20 {
                let t = k as f64 * 0.05;
                p.advance(t, 0.05, &[3.0 * (5.0 * t).cos(), -4.0], &mut u);
            }
            p.state().to_vec()
        };
        let fine = run(128);
        let err = |s: usize| {
            run(s)
                .iter()
                .zip(&fine)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let (e2, e4, e8) = (err(2), err(4), err(8));
        assert!(e2 < 1e-2, "{e2}");
        assert!((12.0..20.0).contains(&(e2 / e4)), "{e2} {e4}");
        assert!((12.0..20.0).contains(&(e4 / e8)), "{e4} {e8}");
    }

    #[test]
    fn new_refuses_bad_dimensions() {
        let e = PlantSim::new(
            Box::new(Example1),
            vec![0.0; 4],
            vec![DeadZone::IDENTITY],
            1,
        )
        .unwrap_err();
        assert_eq!(e.field(), "plant.dead_zone");
        let e = PlantSim::new(
            Box::new(Example1),
            vec![0.0; 4],
            vec![
                DeadZone::IDENTITY,
                DeadZone {
                    b_l: f64::NAN,
                    ..DeadZone::IDENTITY
                },
            ],
            1,
        )
        .unwrap_err();
        assert_eq!(e.field(), "plant.dead_zone[1].b_l");
    }
}
