//! `plant-daemon`'s command line and the settings it resolves to: the config file (or a built-in
//! example) with the `--period`, `--duration` and `--loop-name` overrides applied and checked.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use fuzzloop_rt::config::{ConfigError, ConfigFile, LoopConfig};
use fuzzloop_transport::node::DaemonArgs;

use crate::config::PlantSection;

/// The config as the plant reads it: its own `[plant]` strictly, the other sections opaque.
pub type PlantConfigFile = ConfigFile<toml::Value, toml::Value, PlantSection>;

/// plant-daemon: the simulated plant of a fuzzloop loop. It owns the clock: each tick it
/// publishes y at the deadline, waits for the controller's command, and integrates its model
/// with the command held through the dead zone.
#[derive(Debug, Clone, Parser, Default)]
#[command(name = "plant-daemon", version)]
pub struct PlantArgs {
    /// The options both daemons take.
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Lockstep: no clock; wait for every command with no deadline (deterministic, equals `sim`).
    #[arg(long)]
    pub lockstep: bool,
}

/// Everything the plant node needs from the command line and the config, checked.
#[derive(Debug, Clone)]
pub struct PlantSettings {
    /// The config's path, or the built-in example's name.
    pub config_label: String,
    /// The config's `name`.
    pub name: String,
    /// `[loop]`, with `--loop-name` applied.
    pub loop_cfg: LoopConfig,
    /// The period T.
    pub period: Duration,
    /// The duration D.
    pub duration: Duration,
    /// `run.bound`.
    pub bound: f64,
    /// N = round(D / T) ≥ 1.
    pub ticks: u64,
    /// `--lockstep`.
    pub lockstep: bool,
    /// `--out`, or the default run directory.
    pub out: PathBuf,
    /// `[plant]`.
    pub plant: PlantSection,
}

impl PlantSettings {
    /// `"lockstep"` or `"run"` (plant.json's `mode`).
    pub fn mode(&self) -> &'static str {
        if self.lockstep { "lockstep" } else { "run" }
    }

    /// Reads the config and applies the overrides. Every error names the field.
    pub fn from_args(args: &PlantArgs) -> Result<Self, ConfigError> {
        let source = args.common.source()?;
        let file = PlantConfigFile::load(&source)?;
        let r = args.common.overrides(None).apply(&file.run, &file.loop_)?;
        let out = args
            .common
            .out_dir(if args.lockstep { "lockstep" } else { "run" });
        Ok(PlantSettings {
            config_label: source.label(),
            name: file.name.clone(),
            loop_cfg: r.loop_cfg,
            period: r.period,
            duration: r.duration,
            bound: file.run.bound,
            ticks: r.ticks,
            lockstep: args.lockstep,
            out,
            plant: file.plant,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<PlantArgs, clap::Error> {
        PlantArgs::try_parse_from(std::iter::once("plant-daemon").chain(args.iter().copied()))
    }

    #[test]
    fn defaults_to_example_1_with_its_loop() {
        let s = PlantSettings::from_args(&parse(&[]).unwrap()).unwrap();
        assert_eq!(s.config_label, "example1");
        assert_eq!(s.loop_cfg.name, "example1");
        assert_eq!(s.ticks, 20_000);
        assert_eq!(s.mode(), "run");
        assert!(s.out.starts_with("runs"));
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
            "--out",
            "x",
        ])
        .unwrap();
        let s = PlantSettings::from_args(&a).unwrap();
        assert_eq!(
            (s.ticks, s.loop_cfg.name.as_str(), s.mode()),
            (4_000, "bench-7", "lockstep")
        );
        assert_eq!(s.out, PathBuf::from("x"));
    }

    #[test]
    fn bad_values_name_their_field() {
        // (What clap refuses of the shared options: fuzzloop_transport::node's tests.)
        let e = PlantSettings::from_args(&parse(&["--loop-name", "a/b"]).unwrap()).unwrap_err();
        assert_eq!(e.field(), Some("--loop-name"));
        let e = PlantSettings::from_args(&parse(&["--period", "1s", "--duration", "1ms"]).unwrap())
            .unwrap_err();
        assert_eq!(e.field(), Some("--duration"));
        let e = PlantSettings::from_args(&parse(&["--config", "/nonexistent.toml"]).unwrap())
            .unwrap_err();
        assert!(e.to_string().contains("/nonexistent.toml"), "{e}");
    }
}
