//! fuzzloop-controller: the Tong–Li adaptive fuzzy output-feedback controller.
//!
//! - [`control`]: the law and its fixed-period discretization, pure maths (no IPC, no clock, no IO):
//!   the crate fuzzloop-law (`controller-daemon/law/`), re-exported under its old path.
//! - [`config`]: the `[controller]` and `[reference]` config sections and their validation.
//! - [`node`]: the controller node of `controller-daemon`: the handshake, the receive → step →
//!   publish loop with its wait strategies, the latency phases and the output files.

pub mod config;
pub use fuzzloop_law as control;
pub mod node;
