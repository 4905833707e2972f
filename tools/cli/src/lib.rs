//! The `fuzzloop` tool as a library: the commands' logic, which the thin binary (`main.rs`) and
//! the integration tests call.
//!
//! - [`cli`]: the command line (clap types).
//! - [`builtin`]: the three built-in configs, embedded from `configs/`.
//! - [`sim`]: the in-process closed loop ([`sim::run`], [`sim::simulate`]) and its outputs.
//! - [`trace`]: `trace.csv`. [`report`]: `report.json`. [`plot`]: the PNG figures.
//! - [`summary`]: the human summary and spec §7's figures. [`check`]: `check-config`.
//! - [`commands`]: each subcommand end to end. [`error`]: the error type the binary maps to exit
//!   codes.

pub mod builtin;
pub mod check;
pub mod cli;
pub mod commands;
pub mod error;
pub mod out_dir;
pub mod plot;
pub mod report;
pub mod sim;
pub mod summary;
pub mod trace;

pub use error::ToolError;
