//! The error types of fuzzloop-rt: the loop machinery's ([`RtError`]), and the one every config
//! section reports through ([`ConfigError`], re-exported by [`crate::config`]; here so that
//! [`crate::limits`] and [`crate::config`] both use it without importing each other).
//!
//! Only what stops a loop from being set up is an error: a core that does not exist, a period of
//! zero, a histogram that cannot be built, a log that cannot be written or read. A real-time setting
//! that the kernel refuses (SCHED_FIFO, mlockall) is *not* an error; it is recorded as text in
//! [`crate::affinity::RtGranted::refused`] and the loop runs without it.

/// Why a piece of the loop machinery could not be set up or a log not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// The requested CPU core does not exist (or this process may not use it).
    #[error("core {core} does not exist; the available cores are {available:?}")]
    NoSuchCore {
        /// The core that was asked for.
        core: usize,
        /// The cores this process may run on.
        available: Vec<usize>,
    },
    /// The core exists but the kernel refused to pin the thread to it (a cpuset, for example).
    #[error("cannot pin to core {core}: {reason}")]
    PinFailed {
        /// The core that was asked for.
        core: usize,
        /// The OS error.
        reason: String,
    },
    /// A ticker period of zero nanoseconds.
    #[error("the ticker period must be at least 1 ns")]
    ZeroPeriod,
    /// A latency histogram could not be built (a bound too small).
    #[error("latency histogram with max {max_ns} ns: {reason}")]
    Histogram {
        /// The requested largest trackable value.
        max_ns: u64,
        /// hdrhistogram's reason.
        reason: String,
    },
    /// A latency phase name that is not usable as an interval-log tag, or is given twice.
    #[error("latency phase name `{name}`: {reason}")]
    PhaseName {
        /// The offending name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Writing or reading a file (an interval log, a CSV).
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// An interval log could not be written or parsed.
    #[error("interval log: {0}")]
    Log(String),
    /// The signal handlers could not be installed.
    #[error("cannot install the SIGINT/SIGTERM handler: {0}")]
    Signal(String),
}

/// A config value that is wrong, with the dotted path of the field (`controller.subsystem[0].k`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML did not parse, or did not fit the schema (unknown field, wrong type, missing field).
    /// The message is the TOML parser's, which names the key and the line.
    #[error("{0}")]
    Parse(String),
    /// A field parsed but its value is not acceptable.
    #[error("{field}: {message}")]
    Invalid {
        /// Dotted path of the offending field, e.g. `controller.subsystem[1].k`.
        field: String,
        /// What is wrong and what would be right.
        message: String,
    },
    /// The file could not be read.
    #[error("cannot read config {path}: {message}")]
    Io {
        /// The path that was tried.
        path: String,
        /// The OS error.
        message: String,
    },
}

/// A parameter the maths crates refuse (fuzzloop-law, fuzzloop-models) is the config error it
/// stands for: the same field and the same message (both display as `field: reason`).
impl From<fuzzloop_param::ParamError> for ConfigError {
    fn from(e: fuzzloop_param::ParamError) -> Self {
        let (field, message) = e.into_parts();
        ConfigError::Invalid { field, message }
    }
}

impl ConfigError {
    /// Shorthand for [`ConfigError::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The field this error names, when it names one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }
}
