//! The argument types that several commands share (clap types): the config choice, the wait,
//! plant and transport choices, `fuzzloop run`'s arguments (which `soak` and `bench` take too),
//! and the value parsers of durations and `--inject`. [`crate::cli`] composes them into the
//! command line; the commands import them from here, never from `cli`.

use clap::{Args, ValueEnum};
use fuzzloop_faults::inject::InjectSpec;
use fuzzloop_rt::config::WaitStrategy;
use std::path::PathBuf;
use std::time::Duration;

pub use fuzzloop_rt::duration::parse_duration_arg;

/// Which config a run uses: a built-in example or a file (neither: Example 1).
#[derive(Debug, Clone, Args, Default)]
pub struct ConfigChoice {
    /// A built-in config: 1, 2 (the paper's examples) or 3 (a third-order system).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=3), conflicts_with = "config")]
    pub example: Option<u8>,
    /// A TOML config file (see configs/).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// `--inject`'s value parser: a bad item is refused naming it (exit 2).
pub use fuzzloop_faults::inject::parse_arg as parse_inject_arg;

/// How the controller waits for each sample (contract.md's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WaitArg {
    /// Poll in a busy loop: lowest latency, one core at 100 %.
    Spin,
    /// Sleep until shortly before the expected sample, then spin (the default).
    Predict,
    /// The transport's blocking receive (an iceoryx2 event, or a blocking socket read): low CPU,
    /// higher latency.
    Blocking,
}

impl From<WaitArg> for WaitStrategy {
    fn from(w: WaitArg) -> Self {
        match w {
            WaitArg::Spin => WaitStrategy::Spin,
            WaitArg::Predict => WaitStrategy::Predict,
            WaitArg::Blocking => WaitStrategy::Blocking,
        }
    }
}

/// Which plant `run` closes the loop with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum PlantArg {
    /// plant-daemon: the config's simulated plant.
    #[default]
    Sim,
    /// Your own plant process (PROTOCOL.md; e.g. examples/python-plant/plant.py): `run` starts
    /// only controller-daemon, records the plant's telemetry, and waits `--plant-timeout` for the
    /// plant to announce itself. The config needs no [plant].
    External,
}

/// Which transport the daemons use (`fuzzloop_transport::select`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum TransportArg {
    /// iceoryx2 zero-copy shared memory (the default).
    #[default]
    Iceoryx2,
    /// UDP datagrams on 127.0.0.1 (the samples' bytes; ports from the loop name).
    Udp,
    /// Unix datagram sockets in /tmp/fuzzloop-<loop>.uds/.
    Uds,
    /// zenoh over TCP: the daemons may run on two hosts ([zenoh] table, FUZZLOOP_ZENOH_*;
    /// docs/zenoh.md).
    Zenoh,
}

impl From<TransportArg> for fuzzloop_transport::select::TransportKind {
    fn from(t: TransportArg) -> Self {
        use fuzzloop_transport::select::TransportKind;
        match t {
            TransportArg::Iceoryx2 => TransportKind::Iceoryx2,
            TransportArg::Udp => TransportKind::Udp,
            TransportArg::Uds => TransportKind::Uds,
            TransportArg::Zenoh => TransportKind::Zenoh,
        }
    }
}

impl From<fuzzloop_transport::select::TransportKind> for TransportArg {
    fn from(t: fuzzloop_transport::select::TransportKind) -> Self {
        use fuzzloop_transport::select::TransportKind;
        match t {
            TransportKind::Iceoryx2 => TransportArg::Iceoryx2,
            TransportKind::Udp => TransportArg::Udp,
            TransportKind::Uds => TransportArg::Uds,
            TransportKind::Zenoh => TransportArg::Zenoh,
        }
    }
}

/// `fuzzloop run`.
#[derive(Debug, Clone, Args, Default)]
pub struct RunArgs {
    /// The config.
    #[command(flatten)]
    pub choice: ConfigChoice,
    /// How long to run, with a unit (`20s`); default: the config's run.duration.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub duration: Option<Duration>,
    /// The control period T, with a unit (`1ms`, `100us`); default: the config's run.period.
    #[arg(long, value_name = "PERIOD", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub period: Option<Duration>,
    /// Where to write; default runs/run-<UTC timestamp>/ (runs/lockstep-... with --lockstep).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into a non-empty --out: the files fuzzloop writes there (docs/files.md) are removed
    /// first, anything else is left. Without it a non-empty --out is refused (exit 2).
    #[arg(long)]
    pub force: bool,
    /// Lockstep: no clock, the plant waits for every command (deterministic; equals `sim`).
    #[arg(long)]
    pub lockstep: bool,
    /// How the controller waits for each sample; default: the config's loop.wait (predict).
    #[arg(long, value_enum, value_name = "WAIT")]
    pub wait: Option<WaitArg>,
    /// The loop name the daemons meet on (service names derive from it); default: loop.name.
    #[arg(long, value_name = "NAME")]
    pub loop_name: Option<String>,
    /// The plant: `sim` (plant-daemon, the config's [plant]) or `external` (your own process,
    /// started separately; see PROTOCOL.md).
    #[arg(long, value_enum, default_value_t = PlantArg::Sim)]
    pub plant: PlantArg,
    /// With `--plant external`: how long to wait for the plant to announce itself (and the
    /// longest silence of a running plant); default 60s.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub plant_timeout: Option<Duration>,
    /// The transport the daemons exchange samples over: iceoryx2, udp, uds or zenoh; default: the
    /// config's loop.transport (iceoryx2).
    #[arg(long, value_enum)]
    pub transport: Option<TransportArg>,
    /// Do not draw the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// `--format svg` also writes each plot as SVG beside its PNG.
    #[arg(long, value_enum, default_value_t)]
    pub format: crate::runner::plot::PlotFormat,
    /// Do not measure the machine's stall floor for 2 s before the run (it is not measured in
    /// lockstep, or with FUZZLOOP_NO_FLOOR set).
    #[arg(long)]
    pub no_floor: bool,
    /// Faults to inject (contract.md, Additions), at the daemons: `stall-plant@T+D` (the plant
    /// really stops), `stall-controller@T+D`, `drop-y=P`, `drop-v=P`, `seed=N`; with
    /// `--lockstep` also `delay-y=D`, `delay-v=D`, `jitter-y=D`, `jitter-v=D`. In lockstep the
    /// trace equals `fuzzloop sim --inject` with the same SPEC.
    #[arg(long, value_name = "SPEC", value_parser = parse_inject_arg)]
    pub inject: Option<InjectSpec>,
}
