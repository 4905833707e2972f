//! `fuzzloop check-config FILE`.

use crate::cli::CheckConfigArgs;
use crate::error::ToolError;
use std::io::Write;

/// `fuzzloop check-config FILE`: prints the checked parameters to `out`, or returns the error.
pub fn check_config<W: Write>(args: &CheckConfigArgs, out: &mut W) -> Result<(), ToolError> {
    crate::check::check_config(&args.file, out)
        .map_err(|e| ToolError::io(std::path::Path::new("<stdout>"), e))??;
    Ok(())
}
