//! fuzzloop-controller: the Tong–Li adaptive fuzzy output-feedback controller.
//!
//! - [`control`]: the law and its fixed-period discretization, pure maths (no IPC, no clock, no IO).
//! - [`config`]: the `[controller]` and `[reference]` config sections and their validation.

pub mod config;
pub mod control;
