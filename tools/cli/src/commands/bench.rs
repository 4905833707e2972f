//! `fuzzloop bench`, end to end: the benchmark's binaries and signals, then [`crate::bench::run`].

use crate::error::ToolError;
use std::io::Write;

/// `fuzzloop bench`: the whole benchmark (see [`crate::bench`]); the tables go to `out`. The
/// caller prints `wrote <dir>` last.
pub fn bench<W: Write>(
    args: &crate::bench::BenchArgs,
    out: &mut W,
) -> Result<crate::bench::BenchOutcome, ToolError> {
    let bins = crate::bench::Binaries::of_this_build()?;
    let stop = fuzzloop_rt::shutdown::Shutdown::install()
        .map_err(|e| ToolError::Daemon(format!("cannot install the signal handlers: {e}")))?;
    let command = std::iter::once("fuzzloop".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    crate::bench::run(args, &command, &bins, &stop, out)
}
