//! `controller-daemon`'s command line and the settings it resolves to: the config file (or a
//! built-in example) with the `--period`, `--duration`, `--loop-name` and `--wait` overrides
//! applied and checked, and the controller built from it.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use fuzzloop_rt::config::{ConfigError, ConfigFile, LoopConfig, WaitStrategy};
use fuzzloop_rt::duration::parse_duration_arg;
use fuzzloop_transport::node::DaemonArgs;

use crate::config::{ControllerSection, ReferenceSection, build_params};
use crate::control::Controller;

/// The config as the controller reads it: its own `[controller]` and `[reference]` strictly,
/// `[plant]` opaque and optional (a config for an external plant has none).
pub type ControllerConfigFile =
    ConfigFile<ControllerSection, ReferenceSection, Option<toml::Value>>;

/// controller-daemon: the Tong–Li controller of a fuzzloop loop. It waits for a plant to
/// announce itself, checks the plant's descriptor against its config, then answers every sample
/// y_k with the command v_k.
#[derive(Debug, Clone, Parser, Default)]
#[command(name = "controller-daemon", version)]
pub struct ControllerArgs {
    /// The options both daemons take.
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Lockstep (the plant's descriptor decides; this flag only warns when they differ).
    #[arg(long)]
    pub lockstep: bool,
    /// How to wait for y: spin, predict (default: the config's loop.wait) or blocking.
    #[arg(long, value_name = "WAIT", value_parser = parse_wait)]
    pub wait: Option<WaitStrategy>,
    /// How long to wait for a plant to announce itself (and, once running, the longest silence
    /// of the plant before it is taken for gone).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, default_value = "30s")]
    pub plant_timeout: Duration,
}

/// clap's value parser for `--wait`.
pub fn parse_wait(s: &str) -> Result<WaitStrategy, String> {
    match s {
        "spin" => Ok(WaitStrategy::Spin),
        "predict" => Ok(WaitStrategy::Predict),
        "blocking" => Ok(WaitStrategy::Blocking),
        other => Err(format!(
            "`{other}` is not a wait strategy; use spin, predict or blocking"
        )),
    }
}

/// Everything the controller node needs, checked.
#[derive(Debug, Clone)]
pub struct ControllerSettings {
    /// The config's path, or the built-in example's name.
    pub config_label: String,
    /// The config's `name`.
    pub name: String,
    /// `[loop]`, with `--loop-name` and `--wait` applied.
    pub loop_cfg: LoopConfig,
    /// The period T.
    pub period: Duration,
    /// The duration D.
    pub duration: Duration,
    /// `run.bound`.
    pub bound: f64,
    /// N = round(D / T) ≥ 1: how many rows to make room for.
    pub ticks: u64,
    /// `--lockstep`.
    pub lockstep: bool,
    /// `--out`, or the default run directory.
    pub out: PathBuf,
    /// `--plant-timeout`.
    pub plant_timeout: Duration,
    /// `[controller]`.
    pub controller: ControllerSection,
    /// `[reference]`.
    pub reference: ReferenceSection,
}

impl ControllerSettings {
    /// Reads the config and applies the overrides. Every error names the field.
    pub fn from_args(args: &ControllerArgs) -> Result<Self, ConfigError> {
        let source = args.common.source()?;
        let file = ControllerConfigFile::load(&source)?;
        let r = args
            .common
            .overrides(args.wait)
            .apply(&file.run, &file.loop_)?;
        let mode = if args.lockstep { "lockstep" } else { "run" };
        Ok(ControllerSettings {
            config_label: source.label(),
            name: file.name.clone(),
            loop_cfg: r.loop_cfg,
            period: r.period,
            duration: r.duration,
            bound: file.run.bound,
            ticks: r.ticks,
            lockstep: args.lockstep,
            out: args.common.out_dir(mode),
            plant_timeout: args.plant_timeout,
            controller: file.controller,
            reference: file.reference,
        })
    }

    /// The controller for this config at this period, and the names of its state entries.
    pub fn build(&self) -> Result<(Controller, Vec<String>), ConfigError> {
        let params = build_params(&self.controller, &self.reference)?;
        let c = crate::config::build_controller(&params, self.period.as_secs_f64())?;
        let names = (0..c.state().len()).map(|k| params.state_name(k)).collect();
        Ok((c, names))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<ControllerArgs, clap::Error> {
        ControllerArgs::try_parse_from(
            std::iter::once("controller-daemon").chain(args.iter().copied()),
        )
    }

    #[test]
    fn defaults_and_overrides() {
        let s = ControllerSettings::from_args(&parse(&[]).unwrap()).unwrap();
        assert_eq!(
            (s.config_label.as_str(), s.loop_cfg.wait, s.plant_timeout),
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
        let s = ControllerSettings::from_args(&a).unwrap();
        assert_eq!(s.loop_cfg.wait, WaitStrategy::Blocking);
        assert_eq!((s.ticks, s.loop_cfg.name.as_str()), (500, "x-1"));
        let (c, names) = s.build().unwrap();
        assert_eq!(c.n(), 1);
        assert_eq!(names[0], "xhat[1,1]");
    }

    #[test]
    fn bad_values_are_refused() {
        assert!(parse(&["--wait", "sleep"]).is_err());
        assert!(parse(&["--plant-timeout", "30"]).is_err());
        let e = ControllerSettings::from_args(&parse(&["--loop-name", ""]).unwrap()).unwrap_err();
        assert_eq!(e.field(), Some("--loop-name"));
    }
}
