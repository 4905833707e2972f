//! fuzzloop-controller: the Tong–Li adaptive fuzzy output-feedback controller as a role of the
//! loop runtime (`fuzzloop_node`).
//!
//! - [`control`]: the law and its fixed-period discretization, pure maths (no IPC, no clock, no IO).
//! - [`config`]: the `[controller]` and `[reference]` config sections and their validation.
//! - [`role`]: the controller role: the receive → step → publish loop with its wait strategies,
//!   its watchdog (freeze, pick up a new plant), its rows.
//! - [`cli`]: the command line, and the daemon (the role run by `fuzzloop_node::node::run`).

pub mod cli;
pub mod config;
pub mod control;
pub mod role;
