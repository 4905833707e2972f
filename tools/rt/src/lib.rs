//! fuzzloop's loop machinery, written once and shared by both daemons and the `fuzzloop` tool.
//!
//! - [`duration`]: the `1ms` / `20s` syntax of periods and durations.
//! - [`config`]: the config file's shape and the [`config::ConfigError`] every section reports with.

pub mod config;
pub mod duration;
