//! fuzzloop's plant daemon: the simulated systems the Tong–Li controller drives, as a role of
//! the loop runtime (`fuzzloop_node`).
//!
//! - [`plant`]: pure maths. The [`plant::Plant`] trait (the model a user implements), the
//!   non-symmetric dead zone of eq. (2) ([`plant::DeadZone`]), a fixed-step RK4 integrator, the
//!   paper's two examples and a third-order example ([`plant::builtin`]), and
//!   [`plant::PlantSim`], which holds a model, its state and its dead zones and advances them over
//!   one tick with the command held (zero-order hold). No IPC, no clock.
//! - [`config`]: the `[plant]` section of a config file and its validation.
//! - [`model`]: the plant behind the runtime's seam ([`model::Simulated`], a
//!   `fuzzloop_node::PlantModel`).
//! - [`cli`]: the command line, and the daemon: the runtime's plant end
//!   (`fuzzloop_node::PlantRole`) over the simulated plant, run by `fuzzloop_node::node::run`.
//!
//! `fuzzloop sim` steps the very same [`plant::PlantSim`] in-process.

pub mod cli;
pub mod config;
pub mod model;
pub mod plant;
