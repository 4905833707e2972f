//! The seam between the loop runtime and the maths: what a plant model and a control law give
//! the two ends of a loop. The maths crates know nothing of this crate; each daemon implements
//! these traits for its maths in a few lines (`plant-daemon` for `PlantSim`, `controller-daemon`
//! for the Tong–Li `Controller`).
//!
//! Every per-tick method must not allocate: the ends call them inside the loop.

/// A plant of the paper's class (eq. 1): n subsystems of orders m_i, one input and one output
/// each, stepped over one control period with the command held.
pub trait PlantModel {
    /// The model's name, as the descriptor carries it (`example1`).
    fn name(&self) -> &str;
    /// The order m_i of each subsystem (n = its length).
    fn orders(&self) -> &[usize];
    /// The names of the state entries (`x11`, `x12`, ..), for the CSV and bound messages.
    fn state_names(&self) -> Vec<String>;
    /// The outputs y_i = x_{i,1} of the current state into `y` (n entries).
    fn output(&self, y: &mut [f64]);
    /// The current state x (Σ m_i entries).
    fn state(&self) -> &[f64];
    /// Advances the state over [t_k, t_k + period_s] with the command `v` held through the dead
    /// zones; the applied inputs u = DZ(v) into `u`.
    fn advance(&mut self, t_k: f64, period_s: f64, v: &[f64], u: &mut [f64]);
}

/// An output-feedback control law: one step per sample, with the hooks the controller end's
/// watchdog needs (freeze the adaptation, reset the observer).
pub trait ControlLaw {
    /// Why a step failed.
    type Error: std::fmt::Display;
    /// The order m_i of each subsystem (n = its length).
    fn orders(&self) -> &[usize];
    /// The discretization's name (`semi-implicit`).
    fn method(&self) -> String;
    /// The state estimate x̂ (Σ m_i entries).
    fn xhat(&self) -> &[f64];
    /// The whole state (x̂, θ, ε̂, ...), checked against `run.bound`.
    fn state(&self) -> &[f64];
    /// One step at plant time `t_k` with outputs `y`: the command into `v` (n entries).
    fn step(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), Self::Error>;
    /// Evaluates the law once at `t` without moving the state (scratch `v`, `g`: n entries
    /// each), so that the step's code and data are in cache after a sleep.
    fn warm_up(&mut self, t: f64, y: &[f64], v: &mut [f64], g: &mut [f64]);
    /// The reference y_r(t) into `yr` (n entries).
    fn reference(&self, t: f64, yr: &mut [f64]);
    /// Freezes (or resumes) the adaptive laws.
    fn set_adaptation_frozen(&mut self, frozen: bool);
    /// Whether the adaptation is frozen.
    fn adaptation_frozen(&self) -> bool;
    /// Resets the observer to x̂(0) (a new plant: the old estimate described the dead one).
    fn reset_observer(&mut self);
}
