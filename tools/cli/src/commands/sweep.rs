//! `fuzzloop sweep`: the loop over a grid of injected faults ([`crate::sweep`]).

use crate::error::ToolError;
use std::io::Write;

/// `fuzzloop sweep` (see [`crate::sweep::sweep`]); returns the directory written.
pub fn sweep<W: Write>(
    args: &crate::sweep::SweepArgs,
    out: &mut W,
) -> Result<std::path::PathBuf, ToolError> {
    crate::sweep::sweep(args, out)
}
