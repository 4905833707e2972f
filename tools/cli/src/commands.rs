//! Each subcommand end to end: load, run, write, print. The binary maps the result to an exit code.

use crate::cli::{CheckConfigArgs, RunArgs, SimArgs};
use crate::error::ToolError;
use crate::runner::out::prepare_out;
use crate::runner::summary;
use crate::sim::{self, SimSettings};
use fuzzloop_rt::out_dir;
use std::io::Write;
use std::path::PathBuf;

/// What `fuzzloop sim` did.
#[derive(Debug, Clone)]
pub struct SimCommandOutcome {
    /// The run directory.
    pub dir: PathBuf,
    /// The files written into it.
    pub files: Vec<PathBuf>,
    /// Whether the run stopped early (exit code 3).
    pub aborted: bool,
}

/// `fuzzloop sim`: runs the loop, writes trace.csv, report.json and the plots into the run
/// directory, and prints the summary to `out`. The caller prints `wrote <dir>` last.
pub fn sim<W: Write>(args: &SimArgs, out: &mut W) -> Result<SimCommandOutcome, ToolError> {
    let cfg = sim::load(&args.choice)?;
    let settings = SimSettings::new(&cfg.file, args.period, args.duration)?;
    if let Some(w) = settings.tick_warning() {
        eprintln!("fuzzloop: {w}");
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| out_dir::default_out_dir("sim"));
    prepare_out(&dir, args.force)?;
    let outcome = match &args.inject {
        Some(spec) => sim::run_injected(&cfg, &settings, spec)?,
        None => sim::run(&cfg, &settings)?,
    };
    let files = sim::write_outputs(&dir, &outcome, (!args.no_plots).then_some(args.format))?;
    summary::write_summary(out, &outcome.report).map_err(|e| ToolError::io(&dir, e))?;
    Ok(SimCommandOutcome {
        dir,
        files,
        aborted: outcome.report.aborted.is_some(),
    })
}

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
    if args.plant == crate::cli::PlantArg::External {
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
pub fn merge<W: Write>(
    args: &crate::cli::MergeArgs,
    out: &mut W,
) -> Result<RunCommandOutcome, ToolError> {
    let outcome = crate::run::merge_dir(&args.dir, args.no_plots, args.format)?;
    summary::write_run_summary(out, &outcome.report).map_err(|e| ToolError::io(&args.dir, e))?;
    Ok(RunCommandOutcome {
        dir: outcome.dir,
        files: outcome.files,
        aborted: outcome.report.aborted.is_some(),
    })
}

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

/// `fuzzloop check-config FILE`: prints the checked parameters to `out`, or returns the error.
pub fn check_config<W: Write>(args: &CheckConfigArgs, out: &mut W) -> Result<(), ToolError> {
    crate::check::check_config(&args.file, out)
        .map_err(|e| ToolError::io(std::path::Path::new("<stdout>"), e))??;
    Ok(())
}
