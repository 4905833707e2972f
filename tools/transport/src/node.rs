//! What both daemons' nodes share around the transport: the error of a node that could not run,
//! mapped to contract.md's exit codes ([`fuzzloop_rt::exit`]).

use std::process::ExitCode;

use fuzzloop_rt::RtError;
use fuzzloop_rt::config::ConfigError;

use crate::TransportError;

/// Why a daemon's node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A bad config value or command-line argument (exit 2).
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The transport could not be set up or failed (exit 1).
    #[error("{0}")]
    Transport(#[from] TransportError),
    /// The loop machinery could not be set up (exit 1).
    #[error("{0}")]
    Rt(#[from] RtError),
    /// A file or directory could not be written (exit 1).
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

impl NodeError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            NodeError::Config(_) => fuzzloop_rt::exit::CONFIG,
            _ => fuzzloop_rt::exit::OTHER,
        }
    }
}

/// A daemon's `main`: iceoryx2 logs only errors (unless `IOX2_LOG_LEVEL` says otherwise), then
/// `body` runs; its error is printed as `<daemon>: <error>` and mapped to its exit code.
pub fn run_daemon(daemon: &str, body: impl FnOnce() -> Result<u8, NodeError>) -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match body() {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("{daemon}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Creates the run directory `dir` (and its parents); the error names it.
pub fn create_out_dir(dir: &std::path::Path) -> Result<(), NodeError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        NodeError::Io(std::io::Error::new(
            e.kind(),
            format!("cannot create {}: {e}", dir.display()),
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_errors_exit_2_the_others_1() {
        let c: NodeError = ConfigError::invalid("loop.name", "bad").into();
        assert_eq!(c.exit_code(), 2);
        let io: NodeError = std::io::Error::other("disk").into();
        assert_eq!(io.exit_code(), 1);
        let e = create_out_dir(std::path::Path::new("/proc/fuzzloop-cannot/x")).unwrap_err();
        assert!(
            e.to_string()
                .contains("cannot create /proc/fuzzloop-cannot/x"),
            "{e}"
        );
        assert_eq!(e.exit_code(), 1);
    }
}
