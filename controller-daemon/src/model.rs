//! The control law behind the runtime's seam: [`TongLi`] is the pure [`Controller`] as the
//! controller end of a loop sees it ([`fuzzloop_node::ControlLaw`]).

use fuzzloop_node::ControlLaw;

use fuzzloop_law::{Controller, StepError};

/// The Tong–Li controller, for the controller end of a loop.
pub struct TongLi(pub Controller);

impl ControlLaw for TongLi {
    type Error = StepError;

    fn orders(&self) -> &[usize] {
        self.0.orders()
    }

    fn method(&self) -> String {
        self.0.method().to_string()
    }

    #[inline]
    fn xhat(&self) -> &[f64] {
        self.0.xhat()
    }

    #[inline]
    fn state(&self) -> &[f64] {
        self.0.state()
    }

    #[inline]
    fn step(&mut self, t_k: f64, y: &[f64], v: &mut [f64]) -> Result<(), StepError> {
        self.0.step(t_k, y, v)
    }

    #[inline]
    fn warm_up(&mut self, t: f64, y: &[f64], v: &mut [f64], g: &mut [f64]) {
        self.0.law_command(t, y, v, g)
    }

    #[inline]
    fn reference(&self, t: f64, yr: &mut [f64]) {
        self.0.reference(t, yr)
    }

    fn set_adaptation_frozen(&mut self, frozen: bool) {
        self.0.set_adaptation_frozen(frozen)
    }

    fn adaptation_frozen(&self) -> bool {
        self.0.adaptation_frozen()
    }

    fn reset_observer(&mut self) {
        self.0.reset_observer()
    }
}
