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
//! - [`handshake`]: both ends of the handshake;
//! - [`rows`]: the preallocated rows of a daemon's CSV;
//! - [`files`]: the typed summary files (`plant.json`, `controller.json`), written by the daemons
//!   and read by `fuzzloop merge` and the tests with the same types;
//! - [`daemon`]: the options both daemons take, their error and exit code, their `main`.
//!
//! A role keeps only what is its own: the plant is driven by the ticker, the controller by
//! arrivals; each gives its per-tick step, its safe behaviour and its rows.

pub mod loop_core;
pub mod daemon;
pub mod files;
pub mod handshake;
pub mod node;
pub mod rows;

pub use loop_core::{LoopCore, Trip};
pub use daemon::{DaemonArgs, NodeError};
pub use node::{LoopEnd, Plan, Role};
