//! Prints a generated chain config (issue 16, `fuzzloop_controller::chain`) to stdout, to run it
//! with `fuzzloop sim --config`:
//!
//! ```text
//! cargo run -p fuzzloop-controller --example chain_config -- N M [PERIOD] [DURATION] [METHOD] > c.toml
//! ```
//!
//! N subsystems (1..=8) of order M (2..=4); PERIOD `1ms`, DURATION `20s`, METHOD `rosenbrock` by
//! default. Exit 2 on bad arguments.

use fuzzloop_controller::chain::{ChainSize, chain_config};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let size = |i: usize, lo: usize, hi: usize| {
        args.get(i)
            .and_then(|a| a.parse::<usize>().ok())
            .filter(|v| (lo..=hi).contains(v))
    };
    let (Some(n), Some(m)) = (size(0, 1, 8), size(1, 2, 4)) else {
        eprintln!("usage: chain_config N(1..=8) M(2..=4) [PERIOD] [DURATION] [METHOD]");
        std::process::exit(2);
    };
    let arg = |i: usize, default: &'static str| args.get(i).map_or(default, String::as_str);
    print!(
        "{}",
        chain_config(
            ChainSize::new(n, m),
            arg(2, "1ms"),
            arg(3, "20s"),
            arg(4, "rosenbrock")
        )
    );
}
