//! `controller-daemon`: the Tong–Li controller of a fuzzloop loop (see `fuzzloop_controller::node`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    fuzzloop_controller::node::run(&fuzzloop_controller::node::ControllerArgs::parse())
}
