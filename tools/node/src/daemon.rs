//! What both daemons' nodes share around the transport: the command-line options both take
//! ([`DaemonArgs`]), the error of a node that could not run, mapped to contract.md's exit codes
//! ([`fuzzloop_rt::exit`]), and a daemon's `main` ([`run_daemon`]).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use fuzzloop_faults::inject::InjectSpec;
use fuzzloop_rt::RtError;
use fuzzloop_rt::config::{ConfigError, ConfigSource, Overrides, WaitStrategy};
use fuzzloop_rt::duration::parse_duration_arg;

use fuzzloop_transport::TransportError;
use fuzzloop_transport::select::TransportKind;

/// The options both daemons take (contract.md), flattened into each one's own `clap` parser.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DaemonArgs {
    /// A TOML config file (see configs/). With neither --config nor --example: Example 1.
    #[arg(long, value_name = "FILE", conflicts_with = "example")]
    pub config: Option<PathBuf>,
    /// A built-in config: 1, 2 or 3.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=3))]
    pub example: Option<u8>,
    /// Where to write this daemon's CSV trace, HdrHistogram log and JSON summary
    /// (`<role>.csv`, `.hlog`, `.json`); default `runs/<mode>-<UTC timestamp>/`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write over this daemon's own files in --out (`<role>.csv`, `.hlog`, `.json`,
    /// `.flight`), which are removed first. Without it a --out that holds any of them is refused
    /// (exit 2); other files there (the other daemon's, `fuzzloop run`'s) never are.
    #[arg(long)]
    pub force: bool,
    /// The period T, with a unit (`1ms`, `100us`); default: the config's run.period. The plant's
    /// and the controller's must be equal (the handshake checks).
    #[arg(long, value_name = "PERIOD", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub period: Option<Duration>,
    /// The run length, with a unit (`20s`); default: the config's run.duration. The plant runs
    /// for it; the controller sizes its recording by it and ends at the plant's LAST sample.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub duration: Option<Duration>,
    /// The loop name (service names derive from it); default: the config's loop.name.
    #[arg(long, value_name = "NAME")]
    pub loop_name: Option<String>,
    /// The transport between plant and controller: iceoryx2 (shared memory), udp, uds or zenoh;
    /// default: the config's loop.transport (iceoryx2).
    #[arg(long, value_name = "TRANSPORT", value_parser = clap::value_parser!(TransportKind))]
    pub transport: Option<TransportKind>,
    /// Faults to inject at this daemon (contract.md, Additions): `stall-plant@T+D`,
    /// `stall-controller@T+D`, `drop-y=P`, `drop-v=P`, `seed=N` (and in lockstep `delay-y=D`,
    /// `delay-v=D`, `jitter-y=D`, `jitter-v=D`). Give both daemons the same SPEC: each injects
    /// its own part of it.
    #[arg(long, value_name = "SPEC", value_parser = fuzzloop_faults::inject::parse_arg)]
    pub inject: Option<InjectSpec>,
}

impl DaemonArgs {
    /// The config these options name (`--config`, `--example`, or Example 1).
    pub fn source(&self) -> Result<ConfigSource, ConfigError> {
        ConfigSource::choose(self.config.as_deref(), self.example)
    }

    /// `--period`, `--duration`, `--loop-name`, and the daemon's own `--wait` if it has one.
    pub fn overrides(&self, wait: Option<WaitStrategy>) -> Overrides {
        Overrides {
            period: self.period,
            duration: self.duration,
            loop_name: self.loop_name.clone(),
            wait,
        }
    }

    /// `--out`, or the default run directory of `mode` (`run`, `lockstep`).
    pub fn out_dir(&self, mode: &str) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| fuzzloop_rt::out_dir::default_out_dir(mode))
    }
}

/// `--wait`'s values.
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

/// The files of daemon `role` in its `--out`: `<role>.csv`, `.hlog`, `.json` and the flight
/// record's symlink `<role>.flight`.
pub fn own_files(role: &str) -> [String; 4] {
    ["csv", "hlog", "json", "flight"].map(|ext| format!("{role}.{ext}"))
}

/// The daemons' `--out` habit: refuses (exit 2) a `dir` that already holds one of `role`'s own
/// files ([`own_files`]) unless `force`, which removes them. Nothing else in `dir` matters, so
/// that both daemons, and `fuzzloop run`, share one directory.
pub fn check_own_files(dir: &std::path::Path, role: &str, force: bool) -> Result<(), NodeError> {
    let there: Vec<String> = own_files(role)
        .into_iter()
        .filter(|f| std::fs::symlink_metadata(dir.join(f)).is_ok())
        .collect();
    if there.is_empty() {
        return Ok(());
    }
    if !force {
        return Err(ConfigError::invalid(
            "--out",
            format!(
                "{} already holds {}: choose another directory, or pass --force to write over them",
                dir.display(),
                there.join(", ")
            ),
        )
        .into());
    }
    for f in there {
        let path = dir.join(&f);
        std::fs::remove_file(&path).map_err(|e| {
            NodeError::Io(std::io::Error::new(
                e.kind(),
                format!("cannot remove {}: {e}", path.display()),
            ))
        })?;
    }
    Ok(())
}

/// Why a daemon's node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A bad config value or command-line argument (exit 2).
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The transport could not be set up or failed (exit 1).
    #[error("{0}")]
    Transport(#[from] TransportError),
    /// The loop machinery could not be set up (exit 1).
    #[error("{0}")]
    Rt(#[from] RtError),
    /// A file or directory could not be written (exit 1).
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The run directory has not the room for the daemon's files (exit 1).
    #[error("{0}")]
    Space(#[from] fuzzloop_rt::space::SpaceError),
    /// The flight record could not be made, or does not fit its tmpfs (exit 1).
    #[error("{0}")]
    Flight(#[from] crate::flight::FlightError),
}

impl NodeError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            NodeError::Config(_) => fuzzloop_rt::exit::CONFIG,
            _ => fuzzloop_rt::exit::OTHER,
        }
    }
}

/// A daemon's `main`: iceoryx2 logs only errors (unless `IOX2_LOG_LEVEL` says otherwise), then
/// `body` runs; its error is printed as `<daemon>: <error>` and mapped to its exit code.
pub fn run_daemon(daemon: &str, body: impl FnOnce() -> Result<u8, NodeError>) -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match body() {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("{daemon}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Creates the run directory `dir` (and its parents); the error names it.
pub fn create_out_dir(dir: &std::path::Path) -> Result<(), NodeError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        NodeError::Io(std::io::Error::new(
            e.kind(),
            format!("cannot create {}: {e}", dir.display()),
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// A daemon's parser, as each daemon flattens the options.
    #[derive(Debug, Parser)]
    struct Daemon {
        #[command(flatten)]
        common: DaemonArgs,
    }

    fn parse(args: &[&str]) -> Result<DaemonArgs, clap::Error> {
        Daemon::try_parse_from(std::iter::once("daemon").chain(args.iter().copied()))
            .map(|d| d.common)
    }

    #[test]
    fn transport_is_chosen_on_the_command_line() {
        assert_eq!(parse(&[]).unwrap().transport, None, "the config's, then");
        assert_eq!(
            parse(&["--transport", "udp"]).unwrap().transport,
            Some(TransportKind::Udp)
        );
        assert_eq!(
            parse(&["--transport", "uds"]).unwrap().transport,
            Some(TransportKind::Uds)
        );
        let e = parse(&["--transport", "tcp"]).unwrap_err();
        assert!(e.to_string().contains("iceoryx2, udp, uds or zenoh"), "{e}");
    }

    #[test]
    fn config_choice_overrides_and_out_dir() {
        assert!(
            parse(&["--period", "1"]).is_err(),
            "a bare number is refused"
        );
        assert!(parse(&["--example", "4"]).is_err());
        assert!(parse(&["--example", "1", "--config", "f.toml"]).is_err());
        let a = parse(&[
            "--example",
            "2",
            "--period",
            "0.5ms",
            "--loop-name",
            "l",
            "--out",
            "x",
        ])
        .unwrap();
        assert_eq!(a.source().unwrap().label(), "example2");
        let o = a.overrides(Some(WaitStrategy::Spin));
        assert_eq!(
            (o.period, o.duration, o.loop_name.as_deref(), o.wait),
            (
                Some(Duration::from_micros(500)),
                None,
                Some("l"),
                Some(WaitStrategy::Spin)
            )
        );
        assert_eq!(a.out_dir("run"), PathBuf::from("x"));
        assert!(parse(&[]).unwrap().out_dir("lockstep").starts_with("runs"));
    }

    #[test]
    fn config_errors_exit_2_the_others_1() {
        let c: NodeError = ConfigError::invalid("loop.name", "bad").into();
        assert_eq!(c.exit_code(), 2);
        let io: NodeError = std::io::Error::other("disk").into();
        assert_eq!(io.exit_code(), 1);
        let e = create_out_dir(std::path::Path::new("/proc/fuzzloop-cannot/x")).unwrap_err();
        assert!(
            e.to_string()
                .contains("cannot create /proc/fuzzloop-cannot/x"),
            "{e}"
        );
        assert_eq!(e.exit_code(), 1);
    }
}
