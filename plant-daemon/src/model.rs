//! The plant maths behind the runtime's seam: [`Simulated`] is a [`PlantSim`] as the plant end
//! of a loop sees it ([`fuzzloop_node::PlantModel`]).

use fuzzloop_node::PlantModel;

use fuzzloop_models::PlantSim;

/// A simulated plant, for the plant end of a loop.
pub struct Simulated(pub PlantSim);

impl PlantModel for Simulated {
    fn name(&self) -> &str {
        self.0.model().name()
    }

    fn orders(&self) -> &[usize] {
        self.0.orders()
    }

    fn state_names(&self) -> Vec<String> {
        self.0.state_names()
    }

    #[inline]
    fn output(&self, y: &mut [f64]) {
        self.0.output(y)
    }

    #[inline]
    fn state(&self) -> &[f64] {
        self.0.state()
    }

    #[inline]
    fn advance(&mut self, t_k: f64, period_s: f64, v: &[f64], u: &mut [f64]) {
        self.0.advance(t_k, period_s, v, u)
    }
}
