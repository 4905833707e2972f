//! The `fuzzloop` tool as a library: the commands' logic, which the thin binary (`main.rs`) and
//! the integration tests call.
//!
//! - [`cli`]: the command line (clap types).
//! - [`builtin`]: the three built-in configs, embedded from `configs/`.
//! - [`sim`]: the in-process closed loop ([`sim::run`], [`sim::simulate`]) and its outputs;
//!   [`virtual_time`]: the same loop with `--inject`'s faults, in virtual time.
//! - [`run`]: the two-process loop (`fuzzloop run`): [`supervise`] starts and watches the
//!   daemons, [`merge`] turns their files into the sim's trace and report, [`latency_plot`] draws
//!   `latency.png`. [`external`] is `run --plant external`, whose [`recorder`] records the plant's telemetry.
//! - [`trace`]: `trace.csv`. [`report`]: `report.json`. [`plot`]: the PNG figures.
//! - [`sweep`]: `fuzzloop sweep`, the loop over a grid of injected faults, in sim.
//! - [`soak`]: `fuzzloop soak`, the run watched for drift (memory, descriptors, latency).
//! - [`summary`]: the human summary and spec §7's figures. [`check`]: `check-config`.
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
pub mod latency_plot;
pub mod merge;
pub mod plot;
pub mod recorder;
pub mod report;
pub mod run;
pub mod sim;
pub mod soak;
pub mod summary;
pub mod supervise;
pub mod sweep;
pub mod trace;
pub mod virtual_time;

pub use error::ToolError;
