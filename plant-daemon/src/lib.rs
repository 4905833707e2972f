//! fuzzloop's plant daemon: the simulated systems the Tong–Li controller drives, as a role of
//! the loop runtime (`fuzzloop_node`).
//!
//! The plant models themselves, pure maths, are the crate `fuzzloop_models`
//! (`plant-daemon/models/`): the `Plant` trait, the dead zone of eq. (2), RK4, the built-in
//! examples and `PlantSim`.
//!
//! - [`config`]: the `[plant]` section of a config file and its validation.
//! - [`model`]: the plant behind the runtime's seam ([`model::Simulated`], a
//!   `fuzzloop_node::PlantModel`).
//! - [`cli`]: the command line, and the daemon: the runtime's plant end
//!   (`fuzzloop_node::PlantRole`) over the simulated plant, run by `fuzzloop_node::node::run`.
//!
//! `fuzzloop sim` steps the very same `PlantSim` in-process.

pub mod cli;
pub mod config;
pub mod model;
