//! The default run directory, `runs/<mode>-<UTC timestamp>/` (contract.md): shared with the
//! daemons through [`fuzzloop_rt::out_dir`].

pub use fuzzloop_rt::out_dir::{default_out_dir, utc_stamp};
