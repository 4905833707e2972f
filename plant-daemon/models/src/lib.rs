//! fuzzloop-models: the plant models fuzzloop's controller drives, pure maths: no IPC, no clock.
//!
//! The plant class is eq. (1) of Tong & Li: n subsystems, subsystem i of order m_i, states
//! x_{i,1..m_i}, one input u_i and one output y_i = x_{i,1}. Every input passes through a
//! non-symmetric dead zone, eq. (2): the controller computes v_i, the plant receives u_i = DZ_i(v_i).
//!
//! - [`Plant`]: a model's vector field. Implement it to add a model.
//! - [`DeadZone`]: eq. (2).
//! - [`Rk4`]: the fixed-step classical Runge–Kutta integrator with scratch allocated once.
//! - [`builtin`]: the models `example1` and `example2` (the paper's section V) and `example3`
//!   (a third-order single-input system of the same class).
//! - [`ExprPlant`]: any plant of the class, its f_{i,j} and d_{i,j} given as expressions
//!   (`model = "expr"` in a config), compiled once by exmex and evaluated allocation-free.
//! - [`PlantSim`]: a model plus its state and dead zones; [`PlantSim::advance`] integrates one control
//!   period with the command held, and allocates nothing.
//! - [`ParamError`]: a parameter the models refuse, with the field it names.
//!
//! The crate takes plain parameters; `fuzzloop_plant::config` reads the `[plant]` section of a
//! config file and builds a [`PlantSim`] from it (`build_plant`). It depends on fuzzloop-param (its error type) and exmex (the expression compiler) only;
//! `.ci/run` checks that no IPC, CLI or config crate enters its dependency tree, and `clippy.toml`
//! beside its `Cargo.toml` refuses `Instant::now` and `SystemTime::now`.

mod dead_zone;
mod expr;
mod models;
mod rk4;
mod sim;

pub use dead_zone::DeadZone;
pub use expr::{ExprPlant, ExprSpec, ExprSubsystem, MAX_OPERANDS};
pub use models::{BUILTIN_MODELS, Example1, Example2, Example3, builtin};
pub use rk4::Rk4;
pub use sim::PlantSim;

pub use fuzzloop_param::ParamError;
pub(crate) use fuzzloop_param::{finite, non_negative, positive};

/// A plant model of the class of eq. (1): the vector field dx = f(t, x, u) and the outputs.
///
/// The state is laid out subsystem by subsystem: x_{1,1..m_1}, x_{2,1..m_2}, ... The input `u` given
/// to [`Plant::derivative`] is already through the dead zone. The model includes its own
/// disturbances d_{i,j}(x).
pub trait Plant: Send {
    /// The model's name (`example1`).
    fn name(&self) -> &str;

    /// The order m_i of each subsystem.
    fn orders(&self) -> &[usize];

    /// The length of the state vector, Σ m_i.
    fn state_len(&self) -> usize {
        self.orders().iter().sum()
    }

    /// The number of inputs (and outputs): one per subsystem.
    fn n_inputs(&self) -> usize {
        self.orders().len()
    }

    /// Writes dx = f(t, x, u) into `dx`; `u` is after the dead zone (eq. 1). `x` and `dx` have
    /// [`Plant::state_len`] entries and `u` has [`Plant::n_inputs`]. Must not allocate.
    fn derivative(&self, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]);

    /// Writes the outputs y_i = x_{i,1}.
    fn output(&self, x: &[f64], y: &mut [f64]) {
        let mut offset = 0;
        for (yi, &m) in y.iter_mut().zip(self.orders()) {
            *yi = x[offset];
            offset += m;
        }
    }
}
