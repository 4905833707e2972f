//! The command line of `fuzzloop` (clap types), as fixed in contract.md: the subcommands and
//! the arguments of those no other module takes. The argument types several commands share are in
//! [`crate::args`], so that the commands import them without importing this module back.

use clap::{Args, Parser, Subcommand};
use fuzzloop_faults::inject::InjectSpec;
use std::path::PathBuf;
use std::time::Duration;

pub use crate::args::{
    ConfigChoice, PlantArg, RunArgs, TransportArg, WaitArg, parse_duration_arg, parse_inject_arg,
};

/// fuzzloop: Tong & Li's adaptive fuzzy output-feedback controller as a real-time loop.
#[derive(Debug, Parser)]
#[command(name = "fuzzloop", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the closed loop in one process (no IPC) at a fixed period; write trace.csv, report.json
    /// and plots.
    Sim(SimArgs),
    /// Run the real-time loop: start plant-daemon and controller-daemon as child processes over
    /// iceoryx2 shared memory (or UDP / Unix datagram sockets: --transport), show progress, and merge their outputs into trace.csv, report.json
    /// and plots (with a latency plot).
    Run(RunArgs),
    /// Validate a config file strictly and print the checked parameters.
    CheckConfig(CheckConfigArgs),
    /// Run the real-time loop for a long time (default 10 minutes), sample both daemons' memory,
    /// open file descriptors and latency every 10 s, and report their trend (soak.json).
    Soak(crate::soak::SoakArgs),
    /// Measure latency: the timer baseline, the ping-pong floor of every transport and wait
    /// strategy, and the closed loop over iceoryx2, UDP and Unix datagram sockets side by side;
    /// print one table, write bench.json, HdrHistogram logs and a percentile plot.
    Bench(crate::bench::BenchArgs),
    /// Run the closed loop in sim over a grid of injected faults (plant stalls, lost samples and
    /// commands, delay and jitter) and write sweep.json, sweep.md and a plot per fault axis.
    Sweep(crate::sweep::SweepArgs),
    /// Merge what the daemons left in DIR (a run of the daemons by hand, a killed daemon's flight
    /// record) into trace.csv, report.json and plots, written into DIR.
    Merge(MergeArgs),
    /// Print a shell completion script for SHELL to stdout (e.g. `fuzzloop completions bash >
    /// ~/.local/share/bash-completion/completions/fuzzloop`).
    Completions(CompletionsArgs),
    /// Print fuzzloop's man page (roff) to stdout (e.g. `fuzzloop man > fuzzloop.1; man
    /// ./fuzzloop.1`).
    Man,
}

/// `fuzzloop sim`.
#[derive(Debug, Clone, Args, Default)]
pub struct SimArgs {
    /// The config.
    #[command(flatten)]
    pub choice: ConfigChoice,
    /// The control period T, with a unit (`1ms`, `100us`); default: the config's run.period.
    #[arg(long, value_name = "PERIOD", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub period: Option<Duration>,
    /// How long to run, with a unit (`20s`); default: the config's run.duration.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub duration: Option<Duration>,
    /// Where to write; default runs/sim-<UTC timestamp>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into a non-empty --out: the files fuzzloop writes there (docs/files.md) are removed
    /// first, anything else is left. Without it a non-empty --out is refused (exit 2).
    #[arg(long)]
    pub force: bool,
    /// Do not draw the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// `--format svg` also writes each plot as SVG beside its PNG.
    #[arg(long, value_enum, default_value_t)]
    pub format: crate::runner::plot::PlotFormat,
    /// Faults to inject, in virtual time (contract.md, Additions): a comma-separated list of
    /// `stall-plant@T+D`, `stall-controller@T+D`, `drop-y=P`, `drop-v=P`, `delay-y=D`,
    /// `delay-v=D`, `jitter-y=D`, `jitter-v=D`, `seed=N`.
    #[arg(long, value_name = "SPEC", value_parser = parse_inject_arg)]
    pub inject: Option<InjectSpec>,
}

/// `fuzzloop merge`.
#[derive(Debug, Clone, Args)]
pub struct MergeArgs {
    /// The directory the daemons wrote into (their `--out`).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Do not draw the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// `--format svg` also writes each plot as SVG beside its PNG.
    #[arg(long, value_enum, default_value_t)]
    pub format: crate::runner::plot::PlotFormat,
}

/// `fuzzloop completions`.
#[derive(Debug, Clone, Args)]
pub struct CompletionsArgs {
    /// The shell: bash, zsh, fish, elvish or powershell.
    #[arg(value_name = "SHELL", value_enum)]
    pub shell: clap_complete::Shell,
}

/// `fuzzloop check-config`.
#[derive(Debug, Clone, Args)]
pub struct CheckConfigArgs {
    /// The TOML config file to check.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_rt::config::WaitStrategy;

    #[test]
    fn parses_sim_and_check_config() {
        let cli = Cli::try_parse_from([
            "fuzzloop",
            "sim",
            "--example",
            "2",
            "--period",
            "0.1ms",
            "--duration",
            "5s",
            "--out",
            "x",
        ])
        .unwrap();
        let Command::Sim(a) = cli.command else {
            panic!("not sim")
        };
        assert_eq!(a.choice.example, Some(2));
        assert_eq!(a.period, Some(Duration::from_micros(100)));
        assert_eq!(a.duration, Some(Duration::from_secs(5)));
        let cli = Cli::try_parse_from(["fuzzloop", "check-config", "f.toml"]).unwrap();
        assert!(matches!(cli.command, Command::CheckConfig(_)));
        let cli = Cli::try_parse_from([
            "fuzzloop",
            "run",
            "--lockstep",
            "--wait",
            "blocking",
            "--loop-name",
            "t-1",
        ])
        .unwrap();
        let Command::Run(r) = cli.command else {
            panic!("not run")
        };
        assert!(r.lockstep);
        assert_eq!(r.wait.map(WaitStrategy::from), Some(WaitStrategy::Blocking));
        assert_eq!(r.loop_name.as_deref(), Some("t-1"));
        assert_eq!((r.plant, r.transport), (PlantArg::Sim, None));
        assert_eq!((r.choice.example, r.duration, r.period), (None, None, None));
        let cli = Cli::try_parse_from(["fuzzloop", "check-config", "f.toml"]).unwrap();
        assert!(matches!(cli.command, Command::CheckConfig(_)));
    }

    #[test]
    fn parses_the_external_plant() {
        let cli = Cli::try_parse_from([
            "fuzzloop",
            "run",
            "--plant",
            "external",
            "--plant-timeout",
            "2m",
        ])
        .unwrap();
        let Command::Run(r) = cli.command else {
            panic!("not run")
        };
        assert_eq!(r.plant, PlantArg::External);
        assert_eq!(r.plant_timeout, Some(Duration::from_secs(120)));
        assert!(Cli::try_parse_from(["fuzzloop", "run", "--plant", "hardware"]).is_err());
        assert!(Cli::try_parse_from(["fuzzloop", "run", "--plant-timeout", "60"]).is_err());
    }

    #[test]
    fn refuses_bare_numbers_bad_examples_and_both_choices() {
        let e = Cli::try_parse_from(["fuzzloop", "sim", "--period", "1"]).unwrap_err();
        assert!(e.to_string().contains("ns, us, ms, s, m"), "{e}");
        assert_eq!(e.exit_code(), 2);
        assert!(Cli::try_parse_from(["fuzzloop", "sim", "--example", "4"]).is_err());
        assert!(
            Cli::try_parse_from(["fuzzloop", "sim", "--example", "1", "--config", "f"]).is_err()
        );
        let e = Cli::try_parse_from(["fuzzloop", "run", "--duration", "20"]).unwrap_err();
        assert!(e.to_string().contains("ns, us, ms, s, m"), "{e}");
        assert!(Cli::try_parse_from(["fuzzloop", "run", "--wait", "sleep"]).is_err());
        assert!(Cli::try_parse_from(["fuzzloop", "run", "--transport", "tcp"]).is_err());
    }

    #[test]
    fn parses_the_transports_and_bench() {
        for (name, t) in [
            ("iceoryx2", TransportArg::Iceoryx2),
            ("udp", TransportArg::Udp),
            ("uds", TransportArg::Uds),
        ] {
            let cli = Cli::try_parse_from(["fuzzloop", "run", "--transport", name]).unwrap();
            let Command::Run(r) = cli.command else {
                panic!("not run")
            };
            assert_eq!(r.transport, Some(t));
            let kind = fuzzloop_transport::select::TransportKind::from(t);
            assert_eq!(kind.name(), name);
            assert_eq!(TransportArg::from(kind), t);
        }
        let cli = Cli::try_parse_from([
            "fuzzloop",
            "bench",
            "--quick",
            "--transports",
            "udp,uds",
            "--waits",
            "spin,blocking",
            "--sweep-period",
            "1ms,100us",
        ])
        .unwrap();
        let Command::Bench(b) = cli.command else {
            panic!("not bench")
        };
        assert!(b.quick);
        assert_eq!(b.transports.map(|t| t.len()), Some(2));
        assert_eq!(b.sweep_period.map(|p| p.len()), Some(2));
        // The peer is a binary of its own (fuzzloop-bench-peer): `fuzzloop` refuses it.
        assert!(Cli::try_parse_from(["fuzzloop", "bench-peer", "--role", "timer"]).is_err());
        let help = <Cli as clap::CommandFactory>::command()
            .render_help()
            .to_string();
        assert!(
            help.contains("bench") && !help.contains("bench-peer"),
            "{help}"
        );
    }
}
