//! `fuzzloop-bench-peer`: one process of `fuzzloop bench` (the ping-pong's ping or pong, or the
//! timer baseline; see `fuzzloop_tools::bench::peer`), started by `bench` from beside the
//! `fuzzloop` binary, never by hand. Exit codes as contract.md's: 0 done, 2 bad command line,
//! 1 anything else.

use clap::Parser;
use fuzzloop_rt::exit;
use fuzzloop_tools::ToolError;
use fuzzloop_tools::bench::BenchPeerArgs;
use std::process::ExitCode;

/// One process of `fuzzloop bench` (started by it, not by hand).
#[derive(Debug, Parser)]
#[command(name = "fuzzloop-bench-peer", version)]
struct Cli {
    /// The peer's settings.
    #[command(flatten)]
    args: BenchPeerArgs,
}

fn main() -> ExitCode {
    // clap prints its own errors and exits with 2 (help and version with 0).
    let cli = Cli::parse();
    match fuzzloop_tools::bench::run_peer(&cli.args) {
        Ok(()) => ExitCode::from(exit::OK),
        Err(e) => {
            eprintln!("fuzzloop-bench-peer: {e}");
            ExitCode::from(match e {
                ToolError::Config(_) | ToolError::Usage(_) => exit::CONFIG,
                ToolError::Io { .. }
                | ToolError::Plot(_)
                | ToolError::Daemon(_)
                | ToolError::Space(_) => exit::OTHER,
            })
        }
    }
}
