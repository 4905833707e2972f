//! The `--out` habit: a non-empty run directory is refused unless `--force`
//! ([`fuzzloop_rt::out_dir::prepare`]), as every command that writes one needs it.

use crate::error::ToolError;
use fuzzloop_rt::out_dir;

/// The `--out` habit of `sim`, `run`, `bench`, `soak` and `sweep`
/// ([`out_dir::prepare`]): a non-empty `dir` is refused (exit 2) unless `force`, and with
/// `force` fuzzloop's own files in it are removed first (said on stderr).
pub fn prepare_out(dir: &std::path::Path, force: bool) -> Result<(), ToolError> {
    match out_dir::prepare(dir, force) {
        Ok(removed) => {
            if let Some(line) = out_dir::removed_line(dir, &removed) {
                eprintln!("fuzzloop: {line}");
            }
            Ok(())
        }
        Err(e @ out_dir::OutDirError::NotEmpty(_)) => Err(ToolError::Usage(e.to_string())),
        Err(out_dir::OutDirError::Io { path, source }) => Err(ToolError::io(&path, source)),
    }
}
