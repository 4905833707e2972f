//! `fuzzloop run` (the simulated plant, or `--plant external`) and `fuzzloop merge DIR`, end to
//! end: plan, supervise the daemons, merge their files, print the run summary.

use crate::args::{PlantArg, RunArgs};
use crate::cli::MergeArgs;
use crate::error::ToolError;
use crate::runner::out::prepare_out;
use crate::runner::summary;
use std::io::Write;
use std::path::PathBuf;

/// What `fuzzloop run` did.
#[derive(Debug, Clone)]
pub struct RunCommandOutcome {
    /// The run directory.
    pub dir: PathBuf,
    /// The files `run` wrote into it (the daemons' own files are there too).
    pub files: Vec<PathBuf>,
    /// Whether the run stopped early (exit code 3).
    pub aborted: bool,
}

/// `fuzzloop run`: validates the config, runs the two daemons, merges their outputs into the run
/// directory, and prints the summary to `out` (progress and the daemons' messages go to stderr).
/// The caller prints `wrote <dir>` last.
pub fn run<W: Write>(args: &RunArgs, out: &mut W) -> Result<RunCommandOutcome, ToolError> {
    if args.plant == PlantArg::External {
        if args.inject.as_ref().is_some_and(|s| !s.is_empty()) {
            return Err(fuzzloop_rt::config::ConfigError::invalid(
                "--inject",
                "is injected at fuzzloop's own daemons, and your plant is not one: inject with the simulated plant (`fuzzloop run --inject ..` or `fuzzloop sim --inject ..`)",
            )
            .into());
        }
        return run_external(args, out);
    }
    if args.plant_timeout.is_some() {
        return Err(fuzzloop_rt::config::ConfigError::invalid(
            "--plant-timeout",
            "applies only with --plant external (the simulated plant is started by run itself)",
        )
        .into());
    }
    let plan = crate::run::plan(args)?;
    prepare_out(&plan.out, args.force)?;
    let bins = crate::run::DaemonBins::of_this_build()?;
    let stop = fuzzloop_rt::shutdown::Shutdown::install()
        .map_err(|e| ToolError::Daemon(format!("cannot install the signal handlers: {e}")))?;
    let console = crate::runner::supervise::Console::stderr();
    let floor = crate::run::pre_run_floor(args, &plan, &console)?;
    let outcome = crate::run::execute(&plan, &bins, &stop, &console)?;
    summary::write_run_summary(out, &outcome.report).map_err(|e| ToolError::io(&plan.out, e))?;
    if let Some(f) = floor {
        writeln!(out, "{}", f.line(&plan, &outcome.report))
            .map_err(|e| ToolError::io(&plan.out, e))?;
    }
    Ok(RunCommandOutcome {
        dir: outcome.dir,
        files: outcome.files,
        aborted: outcome.report.aborted.is_some(),
    })
}

/// `fuzzloop merge DIR` (see [`crate::run::merge_dir`]): the run summary goes to `out`.
pub fn merge<W: Write>(args: &MergeArgs, out: &mut W) -> Result<RunCommandOutcome, ToolError> {
    let outcome = crate::run::merge_dir(&args.dir, args.no_plots, args.format)?;
    summary::write_run_summary(out, &outcome.report).map_err(|e| ToolError::io(&args.dir, e))?;
    Ok(RunCommandOutcome {
        dir: outcome.dir,
        files: outcome.files,
        aborted: outcome.report.aborted.is_some(),
    })
}

/// The default of `--plant-timeout`.
pub const DEFAULT_PLANT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// `fuzzloop run --plant external`: only the controller runs as a child; the user starts the
/// plant ([`crate::external`]).
fn run_external<W: Write>(args: &RunArgs, out: &mut W) -> Result<RunCommandOutcome, ToolError> {
    let timeout = args.plant_timeout.unwrap_or(DEFAULT_PLANT_TIMEOUT);
    let plan = crate::external::plan(args, timeout)?;
    prepare_out(&plan.out, args.force)?;
    let bins = crate::run::DaemonBins::of_this_build()?;
    let stop = fuzzloop_rt::shutdown::Shutdown::install()
        .map_err(|e| ToolError::Daemon(format!("cannot install the signal handlers: {e}")))?;
    let console = crate::runner::supervise::Console::stderr();
    let outcome = crate::external::execute(&plan, &bins, &stop, &console)?;
    summary::write_run_summary(out, &outcome.report).map_err(|e| ToolError::io(&plan.out, e))?;
    Ok(RunCommandOutcome {
        dir: outcome.dir,
        files: outcome.files,
        aborted: outcome.report.aborted.is_some(),
    })
}
