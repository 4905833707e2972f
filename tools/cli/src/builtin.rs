//! The built-in configs (`--example N`), shared with the daemons through [`fuzzloop_rt::builtin`],
//! and which of the paper's figures each one reproduces.

pub use fuzzloop_rt::builtin::{EXAMPLES, example};

/// The paper's figure number of the first plot of an example (Fig. 2 for Example 1, Fig. 9 for
/// Example 2), or `None` for a config that is not one of the paper's.
pub fn first_figure(example: &str) -> Option<u32> {
    match example {
        "example1" => Some(2),
        "example2" => Some(9),
        _ => None,
    }
}
