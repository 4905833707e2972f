//! `plant-daemon`'s command line: the options both daemons take (`fuzzloop_node::DaemonArgs`),
//! `--lockstep` and `--wait`; and the daemon itself, the plant role run by the loop runtime.

use std::process::ExitCode;

use clap::Parser;
use fuzzloop_node::{DaemonArgs, NodeError, Plan};

use crate::config::PlantSection;
use crate::model::Simulated;
use fuzzloop_node::PlantRole;

/// The config file as the plant reads it: `[plant]` strictly, the controller's sections opaque.
pub type PlantConfigFile = fuzzloop_rt::config::ConfigFile<toml::Value, toml::Value, PlantSection>;

/// `plant-daemon`: the simulated plant of a fuzzloop loop. It owns the clock.
#[derive(Debug, Clone, Parser, Default)]
#[command(name = "plant-daemon", version)]
pub struct PlantArgs {
    /// The options both daemons take.
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Run without a clock: publish y_{k+1} as soon as command k is applied.
    #[arg(long)]
    pub lockstep: bool,
    /// How to wait for the tick and the command: spin, predict or blocking (default: the
    /// config's `loop.wait`). Over zenoh, `blocking` leaves zenoh's threads the CPU they need
    /// (docs/zenoh.md).
    #[arg(long, value_name = "WAIT", value_parser = fuzzloop_node::daemon::parse_wait)]
    pub wait: Option<fuzzloop_rt::config::WaitStrategy>,
    /// How long to wait for a controller to answer the descriptor before giving up
    /// (`controller_timeout`, exit 3).
    #[arg(long, value_name = "DURATION", value_parser = fuzzloop_rt::duration::parse_duration_arg, default_value = "30s", allow_hyphen_values = true)]
    pub controller_timeout: std::time::Duration,
}

/// The role `args` describe: the config read once into a [`Plan`] and the plant built from it.
pub fn role(args: &PlantArgs) -> Result<PlantRole<Simulated>, NodeError> {
    let (plan, file) = Plan::load::<toml::Value, toml::Value, PlantSection>(
        &args.common,
        args.lockstep,
        args.wait,
    )?;
    let plant = crate::config::build_plant(&file.plant)?;
    let mut role = PlantRole::new(plan, Simulated(plant))?;
    role.controller_timeout = args.controller_timeout;
    Ok(role)
}

/// Runs the plant daemon and returns its exit code; errors are printed to stderr.
pub fn run(args: &PlantArgs) -> ExitCode {
    fuzzloop_node::node::main(|| role(args))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn parse(args: &[&str]) -> Result<PlantArgs, clap::Error> {
        PlantArgs::try_parse_from(std::iter::once("plant-daemon").chain(args.iter().copied()))
    }

    #[test]
    fn defaults_to_example_1_with_its_loop() {
        let r = role(&parse(&[]).unwrap()).unwrap();
        let p = fuzzloop_node::Role::plan(&r);
        assert_eq!(p.config_label, "example1");
        assert_eq!(p.loop_cfg.name, "example1");
        assert_eq!(p.ticks, 20_000);
        assert_eq!(p.mode().name(), "run");
        assert!(p.out.starts_with("runs"));
        assert_eq!(r.descriptor().watchdog_ticks, p.loop_cfg.watchdog_ticks);
    }

    #[test]
    fn overrides_apply() {
        let a = parse(&[
            "--example",
            "2",
            "--period",
            "0.5ms",
            "--duration",
            "2s",
            "--loop-name",
            "bench-7",
            "--lockstep",
            "--wait",
            "blocking",
            "--out",
            "x",
        ])
        .unwrap();
        let r = role(&a).unwrap();
        let p = fuzzloop_node::Role::plan(&r);
        assert_eq!(p.loop_cfg.wait, fuzzloop_rt::config::WaitStrategy::Blocking);
        assert_eq!(
            (p.ticks, p.loop_cfg.name.as_str(), p.mode().name()),
            (4_000, "bench-7", "lockstep")
        );
        assert_eq!(p.out, PathBuf::from("x"));
        assert_eq!(r.descriptor().watchdog_ticks, 0, "no watchdog in lockstep");
    }

    #[test]
    fn bad_values_name_their_field() {
        // (What clap refuses of the shared options: fuzzloop_node::daemon's tests.)
        let field = |a: &[&str]| match role(&parse(a).unwrap()) {
            Err(NodeError::Config(e)) => e,
            other => panic!("{:?}", other.err()),
        };
        assert_eq!(field(&["--loop-name", "a/b"]).field(), Some("--loop-name"));
        assert_eq!(
            field(&["--period", "1s", "--duration", "1ms"]).field(),
            Some("--duration")
        );
        let e = field(&["--config", "/nonexistent.toml"]);
        assert!(e.to_string().contains("/nonexistent.toml"), "{e}");
    }
}
