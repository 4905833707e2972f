//! fuzzloop-controller: the Tong–Li adaptive fuzzy output-feedback controller as a role of the
//! loop runtime (`fuzzloop_node`).
//!
//! The law itself, pure maths, is the crate `fuzzloop_law` (`controller-daemon/law/`).
//!
//! - [`chain`]: generated configs of n chains of m integrators, for sizing (issue 16).
//! - [`config`]: the `[controller]` and `[reference]` config sections and their validation.
//! - [`model`]: the law behind the runtime's seam ([`model::TongLi`], a
//!   `fuzzloop_node::ControlLaw`).
//! - [`cli`]: the command line, and the daemon: the runtime's controller end
//!   (`fuzzloop_node::ControllerRole`) over the Tong–Li law, run by `fuzzloop_node::node::run`.

pub mod chain;
pub mod cli;
pub mod config;
pub mod model;
