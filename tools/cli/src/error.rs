//! The one error type of the `fuzzloop` tool's library; the binary maps it to an exit code.

use fuzzloop_rt::config::ConfigError;

/// What went wrong in a command. Runs that stop early are not errors: they return an outcome with
/// `aborted` set, after writing their files.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// A bad config (the message names the field). Exit code 2.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// A bad command line that clap could not catch. Exit code 2.
    #[error("{0}")]
    Usage(String),
    /// A file could not be written. Exit code 1.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The daemons could not be started, or their files not merged. Exit code 1.
    #[error("{0}")]
    Daemon(String),
    /// The run directory has not the room for the run's files (checked before tick 0). Exit
    /// code 1.
    #[error(transparent)]
    Space(#[from] fuzzloop_rt::space::SpaceError),
    /// A plot could not be drawn. Exit code 1.
    #[error(transparent)]
    Plot(#[from] crate::runner::plot::PlotError),
}

impl ToolError {
    /// An [`ToolError::Io`] for `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        ToolError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
