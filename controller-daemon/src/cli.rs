//! `controller-daemon`'s command line: the options both daemons take (`fuzzloop_node::DaemonArgs`),
//! `--lockstep`, `--wait` and `--plant-timeout`; and the daemon itself, the controller role run by
//! the loop runtime.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use fuzzloop_node::daemon::parse_wait;
use fuzzloop_node::{DaemonArgs, NodeError, Plan};
use fuzzloop_rt::config::{ConfigFile, WaitStrategy};
use fuzzloop_rt::duration::parse_duration_arg;

use crate::config::{ControllerSection, ReferenceSection, build_params};
use crate::model::TongLi;
use fuzzloop_node::ControllerRole;

/// The config file as the controller reads it: `[controller]` and `[reference]` strictly, the
/// plant's section opaque (and optional: an external plant needs none).
pub type ControllerConfigFile =
    ConfigFile<ControllerSection, ReferenceSection, Option<toml::Value>>;

/// `controller-daemon`: the Tong–Li controller of a fuzzloop loop.
#[derive(Debug, Clone, Parser, Default)]
#[command(name = "controller-daemon", version)]
pub struct ControllerArgs {
    /// The options both daemons take.
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Expect a lockstep plant (the plant's descriptor decides; a mismatch is noted).
    #[arg(long)]
    pub lockstep: bool,
    /// How to wait for y: spin, predict or blocking (default: the config's `loop.wait`).
    #[arg(long, value_name = "WAIT", value_parser = parse_wait)]
    pub wait: Option<WaitStrategy>,
    /// How long to wait for a plant, and for a silent plant before giving up.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, default_value = "30s", allow_hyphen_values = true)]
    pub plant_timeout: Duration,
}

/// The role `args` describe: the config read once into a [`Plan`] and the controller built from
/// it.
pub fn role(args: &ControllerArgs) -> Result<ControllerRole<TongLi>, NodeError> {
    let (plan, file) = Plan::load::<ControllerSection, ReferenceSection, Option<toml::Value>>(
        &args.common,
        args.lockstep,
        args.wait,
    )?;
    let params = build_params(&file.controller, &file.reference)?;
    let controller = crate::config::build_controller(&params, plan.period_s())?;
    let names = (0..controller.state().len())
        .map(|k| params.state_name(k))
        .collect();
    let policy = crate::model::gap_policy(&plan.loop_cfg, plan.period_s());
    Ok(ControllerRole::new(
        plan,
        TongLi::new(controller, policy),
        names,
        args.plant_timeout,
    )?)
}

/// Runs the controller daemon and returns its exit code; errors are printed to stderr.
pub fn run(args: &ControllerArgs) -> ExitCode {
    fuzzloop_node::node::main(|| role(args))
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_node::Role;

    fn parse(args: &[&str]) -> Result<ControllerArgs, clap::Error> {
        ControllerArgs::try_parse_from(
            std::iter::once("controller-daemon").chain(args.iter().copied()),
        )
    }

    #[test]
    fn defaults_and_overrides() {
        let r = role(&parse(&[]).unwrap()).unwrap();
        assert_eq!(
            (
                r.plan().config_label.as_str(),
                r.plan().loop_cfg.wait,
                r.plant_timeout
            ),
            ("example1", WaitStrategy::Predict, Duration::from_secs(30))
        );
        let a = parse(&[
            "--example",
            "3",
            "--wait",
            "blocking",
            "--plant-timeout",
            "2s",
            "--period",
            "2ms",
            "--duration",
            "1s",
            "--loop-name",
            "x-1",
        ])
        .unwrap();
        let r = role(&a).unwrap();
        assert_eq!(r.plan().loop_cfg.wait, WaitStrategy::Blocking);
        assert_eq!(
            (r.plan().ticks, r.plan().loop_cfg.name.as_str()),
            (500, "x-1")
        );
        assert_eq!(r.controller.controller.n(), 1);
        assert_eq!(r.expected.period_ns, 2_000_000);
    }

    #[test]
    fn bad_values_are_refused() {
        assert!(parse(&["--wait", "sleep"]).is_err());
        assert!(parse(&["--plant-timeout", "30"]).is_err());
        match role(&parse(&["--loop-name", ""]).unwrap()) {
            Err(NodeError::Config(e)) => assert_eq!(e.field(), Some("--loop-name")),
            other => panic!("{:?}", other.err()),
        }
    }
}
