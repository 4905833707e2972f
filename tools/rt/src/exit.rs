//! The exit codes of contract.md, which users' scripts rely on: the same for `fuzzloop` and both
//! daemons.

/// The run finished; its files are written.
pub const OK: u8 = 0;
/// Any other failure (a transport, a file, a plot).
pub const OTHER: u8 = 1;
/// Bad command line or config; nothing was run.
pub const CONFIG: u8 = 2;
/// The run stopped early (a state left its bound, a peer died, a signal); the files are
/// written, with `aborted`.
pub const STOPPED_EARLY: u8 = 3;
