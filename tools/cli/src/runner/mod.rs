//! What every command's run is made of, whichever command runs it: [`supervise`] starts and
//! watches the daemons, [`merge`] turns their files into the run's trace and report, [`recorder`]
//! records an external plant's telemetry; [`trace`] is `trace.csv`, [`report`] `report.json`,
//! [`plot`] the time plots and [`latency_plot`] `latency.png`; [`summary`] the human summary; [`out`] the `--out` habit.
//! The commands (`crate::commands`, `crate::run`, `crate::bench`, ...) use these; nothing here
//! uses a command.

pub mod latency_plot;
pub mod merge;
pub mod out;
pub mod plot;
pub mod recorder;
pub mod report;
pub mod summary;
pub mod supervise;
pub mod trace;
