//! `fuzzloop completions SHELL` and `fuzzloop man`: the command line described for shells and
//! for man(1).

use crate::error::ToolError;
use std::io::Write;

/// `fuzzloop completions SHELL`: the completion script of SHELL for the whole command line,
/// to `out`.
pub fn completions<W: Write>(shell: clap_complete::Shell, out: &mut W) -> Result<(), ToolError> {
    let mut cmd = <crate::cli::Cli as clap::CommandFactory>::command();
    // Into memory first: clap_complete panics on a failed write (a closed pipe).
    let mut script = Vec::new();
    clap_complete::generate(shell, &mut cmd, "fuzzloop", &mut script);
    out.write_all(&script)
        .and_then(|()| out.flush())
        .or_else(stdout_closed)
}

/// A reader that stopped early (`fuzzloop man | head`) is no error; any other write error is.
fn stdout_closed(e: std::io::Error) -> Result<(), ToolError> {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        Ok(())
    } else {
        Err(ToolError::io(std::path::Path::new("<stdout>"), e))
    }
}

/// `fuzzloop man`: the man page (roff), every subcommand in it, to `out`.
pub fn man<W: Write>(out: &mut W) -> Result<(), ToolError> {
    let cmd = <crate::cli::Cli as clap::CommandFactory>::command();
    let write = |out: &mut W| -> std::io::Result<()> {
        clap_mangen::Man::new(cmd.clone()).render(out)?;
        // Then each visible subcommand's own page (`fuzzloop-sim`, as git's are named), in the
        // same stream: its synopsis and every option.
        for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
            let page = sub
                .clone()
                .name(format!("fuzzloop-{}", sub.get_name()))
                .bin_name(format!("fuzzloop {}", sub.get_name()))
                .version(cmd.get_version().unwrap_or_default().to_string());
            clap_mangen::Man::new(page).render(out)?;
        }
        out.flush()
    };
    write(out).or_else(stdout_closed)
}
