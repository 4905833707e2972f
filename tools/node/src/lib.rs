//! fuzzloop-node: the loop runtime both daemons run, with each daemon a [`Role`] plugged into it
//! (the shape of copper-rs's runtime: one engine, tasks plugged in).
//!
//! What exists once, here, for both roles:
//!
//! - [`node`]: the node sequence (run directory, status printer, transport, pinning and RT,
//!   shutdown, pre-allocation, handshake and loop, settling the peer question, the files), the
//!   [`Role`] trait and the resolved settings ([`Plan`]);
//! - [`loop_core`]: what every loop keeps while it runs ([`LoopCore`]): latency phases, CSV rows,
//!   rejection counts, watchdog trips with the dead-or-slow question, counters, the status line,
//!   and the `run.bound` rule;
//! - [`plant_end`] and [`controller_end`]: the two ends of a loop, each a [`Role`]: the plant's
//!   clock-owning loop (and lockstep) with its watchdog and safe state, the controller's
//!   arrival-driven loop with its waits, its watchdog and the pick-up of a new plant;
//! - [`model`]: the seam to the maths: [`PlantModel`] and [`ControlLaw`];
//! - [`handshake`]: both sides of the handshake;
//! - [`flight`]: the flight record, what a daemon records as it runs, in a file that outlives
//!   the process (read back by `fuzzloop merge` after a kill);
//! - [`rows`]: the rows of a daemon's CSV, in its flight record;
//! - [`files`]: the typed summary files (`plant.json`, `controller.json`), written by the daemons
//!   and read by `fuzzloop merge` and the tests with the same types;
//! - [`daemon`]: the options both daemons take, their error and exit code, their `main`.
//!
//! A daemon is its maths behind [`PlantModel`] or [`ControlLaw`], its config schema and its
//! command line: the plant end is driven by the ticker, the controller end by arrivals, and the
//! maths gives the per-tick step.

pub mod controller_end;
pub mod daemon;
pub mod files;
pub mod flight;
pub mod handshake;
pub mod loop_core;
pub mod model;
pub mod node;
pub mod plant_end;
pub mod rows;

pub use controller_end::ControllerRole;
pub use daemon::{DaemonArgs, NodeError};
pub use loop_core::{LoopCore, Trip};
pub use model::{ControlLaw, GapDone, GapTicks, PlantModel};
pub use node::{LoopEnd, Plan, Role};
pub use plant_end::PlantRole;
