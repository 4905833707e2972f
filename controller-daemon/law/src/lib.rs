//! fuzzloop-law: the Tong & Li adaptive fuzzy output-feedback controller as pure mathematics: no IPC,
//! no clock, no IO (spec `tong-li.md` §2-§5 for the law, §8 for running it at a fixed period).
//!
//! - [`fls`]: Gaussian fuzzy logic systems (14-16), underflow-free, generic over the scalar.
//! - [`mod@reference`]: y_{i,r}(t) as sums of sinusoids with exact derivatives of any order.
//! - [`law`]: observer (21), backstepping chain α_{i,1..m_i} with exact derivatives by nested
//!   forward-mode duals (42, 47/59, 69), the command v_i, adaptive laws (43, 44, 56/63, 70).
//! - [`discretize`]: the fixed-period schemes (semi-implicit frozen-G; linearly-implicit Euler with
//!   the AD Jacobian) and why they are needed.
//! - [`Controller`]: one `step` per tick, allocation-free.
//! - [`gap`]: the gap rule: catching up over ticks the controller never answered, with the y and v
//!   the plant really had, and the re-entry after the plant's safe state (issue 20).
//! - [`params`]: validated parameters ([`ControllerParams`], built from plain numbers by
//!   [`ControllerParams::new`]; `fuzzloop_controller::config::build_params` builds them from a config
//!   file) and the state layout.
//! - [`ParamError`]: a parameter the maths refuses, with the field it names.
//!
//! Orders are capped at [`MAX_ORDER`] = 4 because the nesting depth of the duals is a type.
//!
//! This crate depends on nalgebra, num-dual, thiserror and fuzzloop-param (its error type) only; `.ci/run` checks that no IPC, CLI or
//! config crate enters its dependency tree, and `clippy.toml` beside its `Cargo.toml` refuses
//! `Instant::now` and `SystemTime::now`.

pub mod controller;
pub mod discretize;
pub mod fls;
pub mod gap;
pub mod law;
pub mod params;
pub mod reference;
pub mod scalar;

pub use controller::{Controller, StepError};
pub use discretize::{StiffnessFigure, stiffness_figure};
pub use gap::{Applied, GapOutcome, GapPolicy, GapSource, GapStepper, Reentry};
pub use params::{
    ActuatorLimit, ControllerParams, LimitFeed, MAX_DIFF_THETA, MAX_ORDER, Method, StepFls,
    SubsystemDesign, SubsystemParams, hurwitz_failure,
};

pub use fuzzloop_param::ParamError;
pub(crate) use fuzzloop_param::{finite, non_negative, positive};
