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

    /// Whether [`answer`](Self::answer) has a gap rule (issue 20). With one, the controller end
    /// resumes the adaptation as soon as the plant answers again after a watchdog trip (the law
    /// itself freezes what must stay frozen); without, the adaptation resumes K samples later.
    fn has_gap_rule(&self) -> bool {
        false
    }

    /// Answers sample `k` (outputs `y` at plant time `t_k`), the command into `v`: a law with a
    /// gap rule first integrates the ticks since its previous answer that it never answered,
    /// with what `gap` knows of them (the samples drained, the commands the plant applied). The
    /// default has none: one [`step`](Self::step).
    fn answer(
        &mut self,
        k: u64,
        t_k: f64,
        y: &[f64],
        gap: &dyn GapTicks,
        v: &mut [f64],
    ) -> Result<GapDone, Self::Error> {
        let _ = (k, gap);
        let frozen = self.adaptation_frozen();
        self.step(t_k, y, v).map(|_| GapDone {
            frozen,
            ..GapDone::default()
        })
    }

    /// Forgets the previous answer (a new plant, whose ticks are not the old one's): the next
    /// answer has no gap.
    fn forget_answers(&mut self) {}

    /// The ticks on which each input's actuator limit clipped the command, when the law has
    /// limits (`None` otherwise).
    fn limited_ticks(&self) -> Option<&[u64]> {
        None
    }
}

/// What the controller end knows of the ticks of a gap, for [`ControlLaw::answer`].
pub trait GapTicks {
    /// The y of a sample of gap tick `tick` that was received but not answered, into `y`;
    /// false when there is none.
    fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool;
    /// The command the plant applied over gap tick `tick`, into `v`; true when it was its safe
    /// command.
    fn applied(&self, tick: u64, v: &mut [f64]) -> bool;
    /// The most gap ticks the controller end can afford to integrate before this answer (a
    /// catch-up bounded in time: a longer gap is treated as one past `loop.max_catchup`).
    fn catchup_limit(&self) -> u64;
}

/// What one [`ControlLaw::answer`] did before its ordinary step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GapDone {
    /// Ticks since the previous answer, minus one (0: no gap).
    pub gap: u64,
    /// Gap ticks integrated.
    pub caught_up: u64,
    /// The gap was longer than `loop.max_catchup`, and was not integrated.
    pub beyond_catchup: bool,
    /// The unmeasured estimates were re-aligned (`loop.reentry = "align"`).
    pub aligned: bool,
    /// The step ran with the adaptation frozen (the command carries `COMMAND_FLAG_FROZEN`).
    pub frozen: bool,
}
