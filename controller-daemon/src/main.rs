//! `controller-daemon`: the Tong–Li controller of a fuzzloop loop (see `fuzzloop_controller::role`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    fuzzloop_controller::cli::run(&fuzzloop_controller::cli::ControllerArgs::parse())
}
