//! `fuzzloop sim`, end to end: load, run in one process, write, print.

use crate::cli::SimArgs;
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
