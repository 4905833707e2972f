//! fuzzloop's plants: the simulated systems the Tong–Li controller drives.
//!
//! - [`plant`]: pure maths, the crate fuzzloop-models (`plant-daemon/models/`) re-exported under its
//!   old path. The [`plant::Plant`] trait (the model a user implements), the
//!   non-symmetric dead zone of eq. (2) ([`plant::DeadZone`]), a fixed-step RK4 integrator, the
//!   paper's two examples and a third-order example ([`plant::builtin`]), and
//!   [`plant::PlantSim`], which holds a model, its state and its dead zones and advances them over one
//!   tick with the command held (zero-order hold). No IPC, no clock.
//! - [`config`]: the `[plant]` section of a config file, its validation, and
//!   [`config::build_plant`], which builds the [`plant::PlantSim`] it describes.
//! - [`node`]: the plant node of `plant-daemon`: the handshake, the clock-owning real-time loop
//!   (and lockstep), the latency phases and the output files.
//!
//! The `plant-daemon` binary wraps a [`plant::PlantSim`] in an IPC node; `fuzzloop sim` steps the very
//! same object in-process.

pub mod config;
pub mod node;
pub use fuzzloop_models as plant;
