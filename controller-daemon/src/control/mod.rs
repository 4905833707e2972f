//! The Tong & Li adaptive fuzzy output-feedback controller as pure mathematics: no IPC, no clock,
//! no IO (spec `tong-li.md` §2-§5 for the law, §8 for running it at a fixed period).
//!
//! - [`fls`]: Gaussian fuzzy logic systems (14-16), underflow-free, generic over the scalar.
//! - [`mod@reference`]: y_{i,r}(t) as sums of sinusoids with exact derivatives of any order.
//! - [`law`]: observer (21), backstepping chain α_{i,1..m_i} with exact derivatives by nested
//!   forward-mode duals (42, 47/59, 69), the command v_i, adaptive laws (43, 44, 56/63, 70).
//! - [`discretize`]: the fixed-period schemes (semi-implicit frozen-G; linearly-implicit Euler with
//!   the AD Jacobian) and why they are needed.
//! - [`Controller`]: one `step` per tick, allocation-free.
//! - [`params`]: validated parameters ([`ControllerParams`], built by [`crate::config::build_params`])
//!   and the state layout.
//!
//! Orders are capped at [`MAX_ORDER`] = 4 because the nesting depth of the duals is a type.

pub mod controller;
pub mod discretize;
pub mod fls;
pub mod law;
pub mod params;
pub mod reference;
pub mod scalar;

pub use controller::{Controller, StepError};
pub use discretize::{StiffnessFigure, stiffness_figure};
pub use params::{ControllerParams, MAX_DIFF_THETA, MAX_ORDER, Method, StepFls, SubsystemParams};
