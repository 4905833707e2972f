//! Each subcommand end to end, one thin module per subcommand: load, run, write, print. The
//! binary (`main.rs`) maps the result to an exit code; the work is in the command modules
//! (`crate::sim`, `crate::run`, `crate::bench`, ...) and the runner's parts (`crate::runner`).

mod bench;
mod check_config;
mod manual;
mod run;
mod sim;
mod soak;
mod sweep;

pub use bench::bench;
pub use check_config::check_config;
pub use manual::{completions, man};
pub use run::{DEFAULT_PLANT_TIMEOUT, RunCommandOutcome, merge, run};
pub use sim::{SimCommandOutcome, sim};
pub use soak::soak;
pub use sweep::sweep;
