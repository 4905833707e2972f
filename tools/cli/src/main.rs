//! `fuzzloop`: parses the command line, calls the library, and maps the outcome to the exit codes of
//! contract.md (0 done, 2 bad command line or config, 3 stopped early, 1 anything else) — here and
//! nowhere else.

use clap::Parser;
use fuzzloop_tools::ToolError;
use fuzzloop_tools::cli::{Cli, Command};
use fuzzloop_tools::commands;
use std::io::Write;
use std::process::ExitCode;

use fuzzloop_rt::exit;

fn exit_code(e: &ToolError) -> u8 {
    match e {
        ToolError::Config(_) | ToolError::Usage(_) => exit::CONFIG,
        ToolError::Io { .. } | ToolError::Plot(_) | ToolError::Daemon(_) | ToolError::Space(_) => {
            exit::OTHER
        }
    }
}

fn ended(aborted: bool) -> u8 {
    if aborted {
        exit::STOPPED_EARLY
    } else {
        exit::OK
    }
}

fn main() -> ExitCode {
    // clap prints its own errors and exits with 2 (help and version with 0).
    let cli = Cli::parse();
    let mut stdout = std::io::stdout().lock();
    let result = match &cli.command {
        Command::Sim(args) => commands::sim(args, &mut stdout).map(|o| {
            let _ = writeln!(stdout, "wrote {}", o.dir.display());
            ended(o.aborted)
        }),
        Command::Run(args) => commands::run(args, &mut stdout).map(|o| {
            let _ = writeln!(stdout, "wrote {}", o.dir.display());
            ended(o.aborted)
        }),
        Command::CheckConfig(args) => commands::check_config(args, &mut stdout).map(|()| exit::OK),
        Command::Soak(args) => commands::soak(args, &mut stdout).map(|o| {
            let _ = writeln!(stdout, "wrote {}", o.dir.display());
            ended(o.aborted)
        }),
        Command::Bench(args) => commands::bench(args, &mut stdout).map(|o| {
            let _ = writeln!(stdout, "wrote {}", o.dir.display());
            exit::OK
        }),
        Command::Merge(args) => commands::merge(args, &mut stdout).map(|o| {
            let _ = writeln!(stdout, "wrote {}", o.dir.display());
            ended(o.aborted)
        }),
        Command::Sweep(args) => commands::sweep(args, &mut stdout).map(|dir| {
            let _ = writeln!(stdout, "wrote {}", dir.display());
            exit::OK
        }),
        Command::Completions(args) => {
            commands::completions(args.shell, &mut stdout).map(|()| exit::OK)
        }
        Command::Man => commands::man(&mut stdout).map(|()| exit::OK),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("fuzzloop: {e}");
            ExitCode::from(exit_code(&e))
        }
    }
}
