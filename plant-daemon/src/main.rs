//! `plant-daemon`: the simulated plant of a fuzzloop loop (see `fuzzloop_plant::node`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    fuzzloop_plant::node::run(&fuzzloop_plant::node::PlantArgs::parse())
}
