//! The `fuzzloop` tool as a library: the commands' logic, which the thin binary (`main.rs`) and
//! the integration tests call.
//!
//! - [`cli`]: the command line (clap types).
//! - [`builtin`]: the three built-in configs, embedded from `configs/`.
//! - [`sim`]: the in-process closed loop ([`sim::run`], [`sim::simulate`]) and its outputs;
//!   [`virtual_time`]: the same loop with `--inject`'s faults, in virtual time.
//! - [`run`]: the two-process loop (`fuzzloop run`). [`external`] is `run --plant external`.
//! - [`runner`]: what the commands' runs are made of: [`runner::supervise`] starts and watches
//!   the daemons, [`runner::merge`] turns their files into the sim's trace and report,
//!   [`runner::recorder`] records an external plant's telemetry; [`runner::trace`]: `trace.csv`,
//!   [`runner::report`]: `report.json`, [`runner::plot`] and [`runner::latency_plot`]: the
//!   figures; [`runner::summary`]: the human summary and spec §7's figures.
//! - [`sweep`]: `fuzzloop sweep`, the loop over a grid of injected faults, in sim.
//! - [`soak`]: `fuzzloop soak`, the run watched for drift (memory, descriptors, latency).
//! - [`netns`]: two network namespaces joined by a veth pair (issue 12's two hosts on one
//!   machine), for the tests and `bench --across-netns`.
//! - [`check`]: `check-config`. [`args`]: the argument types several commands share.
//! - [`commands`]: each subcommand end to end. [`error`]: the error type the binary maps to exit
//!   codes.

pub mod args;
pub mod bench;
pub mod builtin;
pub mod check;
pub mod cli;
pub mod commands;
pub mod error;
pub mod external;
pub mod netns;
pub mod run;
pub mod runner;
pub mod sim;
pub mod soak;
pub mod sweep;
pub mod virtual_time;

pub use error::ToolError;
