//! `plant-daemon`: the simulated plant of a fuzzloop loop (see `fuzzloop_plant::role`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    fuzzloop_plant::cli::run(&fuzzloop_plant::cli::PlantArgs::parse())
}
