//! `fuzzloop soak`: the long run watched for drift ([`crate::soak`]).

use crate::error::ToolError;
use std::io::Write;

/// `fuzzloop soak` (see [`crate::soak::soak`]); the caller prints `wrote <dir>` last.
pub fn soak<W: Write>(
    args: &crate::soak::SoakArgs,
    out: &mut W,
) -> Result<crate::soak::SoakOutcome, ToolError> {
    crate::soak::soak(args, out)
}
