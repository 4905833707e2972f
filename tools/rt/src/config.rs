//! The shape of a fuzzloop config file, and the one error type every section reports through.
//!
//! A config file has these top-level parts:
//!
//! ```toml
//! name = "example1"          # a label, echoed in reports
//! description = "..."        # optional
//! [run]        # period, duration, bound: how long and how fast (this module)
//! [loop]       # loop name, cores, wait strategy, RT settings (this module)
//! [reference]  # y_{i,r}(t)         (fuzzloop-controller)
//! [controller] # the Tong-Li law    (fuzzloop-controller)
//! [plant]      # the simulated plant (fuzzloop-plant)
//! [zenoh]      # optional: the zenoh transport's mode and endpoints (this module)
//! ```
//!
//! [`ConfigFile`] is generic over the three domain sections so that each crate reads, strictly, the
//! sections it owns and carries the others as opaque TOML: `controller-daemon` parses
//! `ConfigFile<ControllerSection, ReferenceSection, toml::Value>`, `plant-daemon` parses
//! `ConfigFile<toml::Value, toml::Value, PlantSection>`, and `fuzzloop check-config` parses all three
//! typed. Every struct uses `deny_unknown_fields`, so a misspelt gain is an error, not a default.

use crate::duration::serde_duration;
use crate::pm_qos::PmQos;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use crate::error::ConfigError;

/// Checks that a number is finite; the error names `field` (fuzzloop-param's check, as a
/// [`ConfigError`]).
pub fn finite(field: &str, v: f64) -> Result<f64, ConfigError> {
    Ok(fuzzloop_param::finite(field, v)?)
}

/// Checks that a number is finite and > 0; the error names `field`.
pub fn positive(field: &str, v: f64) -> Result<f64, ConfigError> {
    Ok(fuzzloop_param::positive(field, v)?)
}

/// Checks that a number is finite and >= 0; the error names `field`.
pub fn non_negative(field: &str, v: f64) -> Result<f64, ConfigError> {
    Ok(fuzzloop_param::non_negative(field, v)?)
}

/// A whole config file. `C`, `R`, `P` are the `[controller]`, `[reference]` and `[plant]` sections;
/// a reader that does not own a section instantiates it as `toml::Value`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile<C, R, P> {
    /// A label for the config, echoed in reports (`example1`, `my-rig`).
    pub name: String,
    /// Free text, ignored by the programs.
    #[serde(default)]
    pub description: Option<String>,
    /// How fast and how long a run goes.
    #[serde(default)]
    pub run: RunConfig,
    /// The real-time loop: names, cores, wait strategy, RT settings, watchdogs.
    #[serde(default, rename = "loop")]
    pub loop_: LoopConfig,
    /// The reference signals y_{i,r}(t).
    pub reference: R,
    /// The controller.
    pub controller: C,
    /// The simulated plant (ignored with an external plant).
    pub plant: P,
    /// The zenoh transport's settings (`--transport zenoh`; ignored by the other transports).
    #[serde(default)]
    pub zenoh: ZenohSection,
}

impl<C, R, P> ConfigFile<C, R, P>
where
    C: for<'de> Deserialize<'de>,
    R: for<'de> Deserialize<'de>,
    P: for<'de> Deserialize<'de>,
{
    /// Parses config text. Schema errors carry the TOML parser's message, which names the key.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let file: Self = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        file.validated()
    }

    /// Parses a config already read into a TOML table (`fuzzloop run` writes the command line's
    /// overrides into the table first). Schema errors name the key and the table it is in
    /// (`` unknown field `substepz` `` ... `` in `controller` ``), but no line: the table has none.
    pub fn from_table(table: toml::Table) -> Result<Self, ConfigError> {
        let file: Self = table.try_into().map_err(|e: toml::de::Error| {
            ConfigError::Parse(e.to_string().trim_end().to_string())
        })?;
        file.validated()
    }

    fn validated(self) -> Result<Self, ConfigError> {
        self.run.validate()?;
        self.loop_.validate()?;
        self.zenoh.validate()?;
        Ok(self)
    }

    /// Reads and parses a config file.
    pub fn from_path(path: &Path) -> Result<Self, ConfigError> {
        Self::from_toml(&ConfigSource::File(path.to_path_buf()).text()?)
    }

    /// Reads and parses the config of `source`.
    pub fn load(source: &ConfigSource) -> Result<Self, ConfigError> {
        Self::from_toml(&source.text()?)
    }
}

/// Where a config comes from: a built-in example (embedded in the binaries, see
/// [`crate::builtin`]) or a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigSource {
    /// A built-in example (`example1`).
    Builtin(&'static str),
    /// A file given with `--config`.
    File(PathBuf),
}

impl ConfigSource {
    /// `--config FILE` or `--example N`, as every command takes them; with neither, Example 1.
    pub fn choose(config: Option<&Path>, example: Option<u8>) -> Result<Self, ConfigError> {
        match (config, example) {
            (Some(path), _) => Ok(ConfigSource::File(path.to_path_buf())),
            (None, n) => {
                let n = n.unwrap_or(1);
                let (name, _) = crate::builtin::example(n).ok_or_else(|| {
                    ConfigError::invalid("--example", format!("must be 1, 2 or 3, got {n}"))
                })?;
                Ok(ConfigSource::Builtin(name))
            }
        }
    }

    /// The config's text: the file read, or the built-in's.
    pub fn text(&self) -> Result<String, ConfigError> {
        match self {
            ConfigSource::File(path) => {
                std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
                    path: path.display().to_string(),
                    message: e.to_string(),
                })
            }
            ConfigSource::Builtin(name) => crate::builtin::EXAMPLES
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, text)| text.to_string())
                .ok_or_else(|| {
                    ConfigError::invalid("--example", format!("no built-in config `{name}`"))
                }),
        }
    }

    /// The built-in example's name (`report.json`'s `example`), `None` for a file.
    pub fn example(&self) -> Option<String> {
        match self {
            ConfigSource::Builtin(name) => Some(name.to_string()),
            ConfigSource::File(_) => None,
        }
    }

    /// The path or the built-in name (`report.json`'s `config`).
    pub fn label(&self) -> String {
        match self {
            ConfigSource::Builtin(name) => name.to_string(),
            ConfigSource::File(p) => p.display().to_string(),
        }
    }
}

/// The command line's overrides of `[run]` and `[loop]`: `--period`, `--duration`,
/// `--loop-name`, `--wait` (each command takes those that concern it).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--period`.
    pub period: Option<Duration>,
    /// `--duration`.
    pub duration: Option<Duration>,
    /// `--loop-name`.
    pub loop_name: Option<String>,
    /// `--wait`.
    pub wait: Option<WaitStrategy>,
}

/// `[run]` and `[loop]` with the command line's [`Overrides`] applied and checked.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// `[loop]`, with `--loop-name` and `--wait` applied.
    pub loop_cfg: LoopConfig,
    /// The period T.
    pub period: Duration,
    /// The duration D.
    pub duration: Duration,
    /// N = ⌈D / T⌉ ≥ 1.
    pub ticks: u64,
}

impl Overrides {
    /// Applies the overrides to `run` and `lp`. Errors name the flag (`--loop-name`,
    /// `--duration`, `--period`) or, without one, the field (`run.duration`).
    pub fn apply(&self, run: &RunConfig, lp: &LoopConfig) -> Result<Resolved, ConfigError> {
        let mut loop_cfg = lp.clone();
        if let Some(name) = &self.loop_name {
            loop_cfg.name = name.clone();
            loop_cfg.validate().map_err(|e| match e {
                ConfigError::Invalid { field, message } if field == "loop.name" => {
                    ConfigError::invalid("--loop-name", message)
                }
                other => other,
            })?;
        }
        if let Some(w) = self.wait {
            loop_cfg.wait = w;
        }
        let period = self.period.unwrap_or(run.period);
        let duration = self.duration.unwrap_or(run.duration);
        let ticks = crate::duration::ticks(duration, period);
        let field = if self.duration.is_some() {
            "--duration"
        } else if self.period.is_some() {
            "--period"
        } else {
            "run.duration"
        };
        if duration < period || ticks == 0 {
            return Err(ConfigError::invalid(
                field,
                format!(
                    "must be at least one period ({}), got {}",
                    crate::duration::format_duration(period),
                    crate::duration::format_duration(duration)
                ),
            ));
        }
        let period_field = if self.period.is_some() {
            "--period"
        } else {
            "run.period"
        };
        crate::limits::check_period(period_field, period)?;
        crate::limits::check_ticks(field, ticks, period)?;
        Ok(Resolved {
            loop_cfg,
            period,
            duration,
            ticks,
        })
    }
}

/// `[run]`: the fixed period, the horizon and the boundedness limit.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The loop period T (`"1ms"`). The command line's `--period` overrides it.
    #[serde(with = "serde_duration")]
    pub period: Duration,
    /// How long a run lasts (`"20s"`). The command line's `--duration` overrides it.
    #[serde(with = "serde_duration")]
    pub duration: Duration,
    /// A run is `bounded` while every state is finite and within ±bound; past it the run aborts.
    pub bound: f64,
    /// Lockstep: no clock, the plant waits for every command (default false). The daemons'
    /// and `fuzzloop run`'s `--lockstep` turn it on too; `fuzzloop sim` ignores it (it is always
    /// in lockstep).
    pub lockstep: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            period: Duration::from_millis(1),
            duration: Duration::from_secs(20),
            bound: 1e6,
            lockstep: false,
        }
    }
}

impl RunConfig {
    /// Checks the values that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("run.bound", self.bound)?;
        if self.duration < self.period {
            return Err(ConfigError::invalid(
                "run.duration",
                format!(
                    "must be at least one period ({}), got {}",
                    crate::duration::format_duration(self.period),
                    crate::duration::format_duration(self.duration)
                ),
            ));
        }
        crate::limits::check_period("run.period", self.period)?;
        crate::limits::check_ticks("run.duration", self.ticks(), self.period)
    }

    /// The number of ticks, N = ⌈duration / period⌉ (a duration that is not a whole number of
    /// periods runs to the next whole tick; [`crate::duration::tick_warning`] says so).
    pub fn ticks(&self) -> u64 {
        crate::duration::ticks(self.duration, self.period)
    }
}

/// How a daemon waits for the peer's sample (`contract.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Poll the transport in a busy loop: lowest latency, one core at 100 %.
    Spin,
    /// Sleep until shortly before the expected sample (deadline + expected latency − spin window),
    /// then spin: near-spin latency at a fraction of the CPU. The default.
    Predict,
    /// The transport's own blocking receive (an iceoryx2 event/WaitSet, or a blocking socket read).
    Blocking,
}

impl std::fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            WaitStrategy::Spin => "spin",
            WaitStrategy::Predict => "predict",
            WaitStrategy::Blocking => "blocking",
        })
    }
}

/// What the plant applies when its watchdog trips.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, tag = "kind")]
pub enum SafeCommand {
    /// v = 0 at once.
    Zero,
    /// Hold the last valid command and ramp it linearly to zero over `ramp`.
    Ramp {
        /// How long the ramp to zero takes.
        #[serde(with = "serde_duration")]
        ramp: Duration,
    },
}

/// `loop.reentry`: the controller's step on the answer after a gap in which the plant was safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReentryRule {
    /// x̂_{i,j+1} := α_{i,j}, j = 1 .. m_i − 1 (the default).
    Align,
    /// The ordinary law from the caught-up state.
    None,
}

impl std::fmt::Display for ReentryRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ReentryRule::Align => "align",
            ReentryRule::None => "none",
        })
    }
}

/// `loop.late_policy`: what the plant does with a command that arrives after its tick's deadline
/// (t_k + `command_deadline`·T).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatePolicy {
    /// Discard it and hold the previous command (the protocol's rule, the default).
    #[default]
    Discard,
    /// Apply it at a later tick: at each tick the plant applies the newest command that has
    /// arrived by that tick's deadline and is newer than the one it applies
    /// (`fuzzloop_faults::inject::LateQueue` has the exact rule). Virtual time only: `sim` and
    /// `run --lockstep`.
    ApplyNext,
}

impl std::fmt::Display for LatePolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LatePolicy::Discard => "discard",
            LatePolicy::ApplyNext => "apply-next",
        })
    }
}

/// `loop.delay_feed`: the command the controller's observer (21) integrates over a tick it
/// answered when the plant applied another one there (a late, held or older command).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DelayFeed {
    /// Its own, undelayed command (the default: docs/tolerance.md measures why).
    #[default]
    Own,
    /// The command the plant applied, learnt from the next sample (the tick is re-integrated).
    /// Measured in `sim` only; the daemons refuse it.
    Applied,
}

impl std::fmt::Display for DelayFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DelayFeed::Own => "own",
            DelayFeed::Applied => "applied",
        })
    }
}

/// `[loop]`: everything about the two-process real-time loop.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// The loop name. Service names derive from it, so two loops with different names never meet.
    pub name: String,
    /// The CPU core the plant daemon is pinned to.
    pub plant_core: usize,
    /// The CPU core the controller daemon is pinned to (must differ from `plant_core`).
    pub controller_core: usize,
    /// How the controller waits for y (and the plant for v): `spin`, `predict` or `blocking`.
    pub wait: WaitStrategy,
    /// How long before a deadline (or an expected sample) a sleeping loop wakes up to spin.
    #[serde(with = "serde_duration")]
    pub spin_window: Duration,
    /// How long, as a fraction of the period, the plant waits for the command answering sample k.
    pub command_deadline: f64,
    /// SCHED_FIFO priority (1-99), or absent for the normal scheduler. Opt-in.
    pub fifo_priority: Option<i32>,
    /// Lock all pages in memory (mlockall). Opt-in.
    pub mlockall: bool,
    /// The CPU wake-up latency bound each daemon holds on `/dev/cpu_dma_latency` while its loop
    /// runs, in µs (default 0: the idle cores poll instead of halting), or `"off"`
    /// ([`crate::pm_qos`]). A refusal is reported, never fatal.
    pub pm_qos_us: PmQos,
    /// The loop thread's timer slack (default 1 ns; the kernel's default is 50 µs, which eats a
    /// 50 µs spin window, see [`crate::process::set_timer_slack_ns`]).
    #[serde(with = "serde_duration")]
    pub timer_slack: Duration,
    /// Watchdog: consecutive ticks without a valid command (plant) or sample (controller) before
    /// the safe state is entered.
    pub watchdog_ticks: u32,
    /// The plant's safe command.
    pub safe_command: SafeCommand,
    /// The longest gap (ticks the controller never answered) that it integrates before it
    /// answers again (issue 20's gap rule); a longer gap is not integrated, and adaptation stays
    /// frozen for the next K answers.
    #[serde(with = "serde_duration")]
    pub max_catchup: Duration,
    /// What the controller does on the answer after a gap in which the plant was in its safe
    /// state: `align` (re-initialise the unmeasured estimates so that χ_{i,j≥2} = 0) or `none`.
    pub reentry: ReentryRule,
    /// With `reentry = "align"`: the factor W the robust term's tanh width ς_i is widened by at
    /// the re-entry, fading back to ς_i with time constant `reentry_fade` (1: not widened). The
    /// default, 1000, makes the robust term nearly linear for the errors a safe episode leaves;
    /// measured on Examples 1 and 2 (gaps of 10 to 100 ticks, four onsets): 100 left Example 2's
    /// 100-tick gap at 2.1× its command envelope, 1000 at 1.6×, 10000 at 1.6× with the tail RMS
    /// further off (docs/timing-faults.md).
    pub reentry_widen: f64,
    /// The widening's fade time constant (default 100 ms: the recovery's peak comes 20–40 ms after
    /// the resume; a 1 s fade moved the tail RMS 2.6×).
    #[serde(with = "serde_duration")]
    pub reentry_fade: Duration,
    /// With `reentry = "align"`: the re-entry bound c (0: none). For 5·`reentry_fade` after a
    /// re-entry (one that was caught up) each command sent is clipped to c times its envelope
    /// (its peak |v_i| over the `reentry_envelope` before the re-entry); the controller's state
    /// stays the law's own.
    pub reentry_bound: f64,
    /// The window of that envelope.
    #[serde(with = "serde_duration")]
    pub reentry_envelope: Duration,
    /// What the plant does with a command that misses its deadline: `discard` (the default) or
    /// `apply-next` ([`LatePolicy`]).
    pub late_policy: LatePolicy,
    /// What the controller's observer is fed on an answered tick over which the plant applied
    /// another command: `own` (the default) or `applied` ([`DelayFeed`]).
    pub delay_feed: DelayFeed,
    /// The transport the daemons meet over: `iceoryx2` (default), `udp` or `uds`. Checked where
    /// the daemons resolve it (`fuzzloop_node::node::Plan::load`, which names this field) and by
    /// `fuzzloop run` and `check-config`: this crate does not know the transports. The daemons'
    /// and `fuzzloop run`'s `--transport` override it.
    pub transport: String,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            name: "fuzzloop".to_string(),
            plant_core: 0,
            controller_core: 1,
            wait: WaitStrategy::Predict,
            spin_window: Duration::from_micros(50),
            command_deadline: 0.5,
            fifo_priority: None,
            mlockall: false,
            pm_qos_us: PmQos::default(),
            timer_slack: Duration::from_nanos(1),
            watchdog_ticks: 10,
            safe_command: SafeCommand::Zero,
            max_catchup: Duration::from_millis(100),
            reentry: ReentryRule::Align,
            reentry_widen: 1000.0,
            reentry_fade: Duration::from_millis(100),
            reentry_bound: 1.4,
            reentry_envelope: Duration::from_secs(2),
            late_policy: LatePolicy::Discard,
            delay_feed: DelayFeed::Own,
            transport: "iceoryx2".to_string(),
        }
    }
}

impl LoopConfig {
    /// Checks the values that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.name.is_empty()
            || self.name.len() > 64
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(ConfigError::invalid(
                "loop.name",
                format!(
                    "`{}` must be 1-64 characters of [A-Za-z0-9_-] (it becomes part of service names)",
                    self.name
                ),
            ));
        }
        if self.plant_core == self.controller_core {
            return Err(ConfigError::invalid(
                "loop.controller_core",
                format!(
                    "must differ from loop.plant_core (both are {}): the two daemons each spin on a core of their own",
                    self.plant_core
                ),
            ));
        }
        // A core this machine does not have is refused here, the one path every command and
        // daemon reads a config through (check-config refuses what a run refuses).
        crate::limits::check_core("loop.plant_core", self.plant_core)?;
        crate::limits::check_core("loop.controller_core", self.controller_core)?;
        if !(self.command_deadline > 0.0 && self.command_deadline < 1.0) {
            return Err(ConfigError::invalid(
                "loop.command_deadline",
                format!(
                    "must be a fraction of the period in (0, 1), got {}",
                    self.command_deadline
                ),
            ));
        }
        if let Some(p) = self.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(ConfigError::invalid(
                "loop.fifo_priority",
                format!("must be 1-99, got {p}"),
            ));
        }
        self.pm_qos_us
            .check()
            .map_err(|m| ConfigError::invalid("loop.pm_qos_us", m))?;
        if self.timer_slack.is_zero() || self.timer_slack > Duration::from_secs(1) {
            return Err(ConfigError::invalid(
                "loop.timer_slack",
                format!(
                    "must be 1ns..=1s, got {}",
                    crate::duration::format_duration(self.timer_slack)
                ),
            ));
        }
        if self.watchdog_ticks == 0 {
            return Err(ConfigError::invalid("loop.watchdog_ticks", "must be >= 1"));
        }
        if !(self.reentry_widen.is_finite() && (1.0..=1e9).contains(&self.reentry_widen)) {
            return Err(ConfigError::invalid(
                "loop.reentry_widen",
                format!(
                    "must be a number in [1, 1e9] (1: the robust term not widened), got {}",
                    self.reentry_widen
                ),
            ));
        }
        if !(self.reentry_bound.is_finite() && (0.0..=1e6).contains(&self.reentry_bound)) {
            return Err(ConfigError::invalid(
                "loop.reentry_bound",
                format!(
                    "must be a number in [0, 1e6] (0: no bound), got {}",
                    self.reentry_bound
                ),
            ));
        }
        if self.reentry_envelope.is_zero() || self.reentry_envelope > Duration::from_secs(3600) {
            return Err(ConfigError::invalid(
                "loop.reentry_envelope",
                format!(
                    "must be > 0 and <= 1h, got {}",
                    crate::duration::format_duration(self.reentry_envelope)
                ),
            ));
        }
        if self.reentry_fade.is_zero() || self.reentry_fade > Duration::from_secs(60) {
            return Err(ConfigError::invalid(
                "loop.reentry_fade",
                format!(
                    "must be > 0 and <= 60s, got {}",
                    crate::duration::format_duration(self.reentry_fade)
                ),
            ));
        }
        Ok(())
    }
}

/// `zenoh.mode`: how a daemon's zenoh session takes part in the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ZenohMode {
    /// A peer: it connects directly to the other daemon (the default).
    #[default]
    Peer,
    /// A client: it reaches the other daemon through the peer or router it connects to.
    Client,
}

impl ZenohMode {
    /// `peer` or `client`, as zenoh's `mode` spells it.
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

impl std::str::FromStr for ZenohMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "peer" => Ok(ZenohMode::Peer),
            "client" => Ok(ZenohMode::Client),
            other => Err(format!("`{other}`: expected \"peer\" or \"client\"")),
        }
    }
}

/// The zenoh link protocols fuzzloop is built with (`tcp`, `tls`, `unixsock-stream`).
pub const ZENOH_PROTOCOLS: [&str; 3] = ["tcp", "tls", "unixsock-stream"];

/// `[zenoh]`: the zenoh transport's settings (`--transport zenoh`, docs/zenoh.md). One file
/// serves both hosts: the controller listens on `listen`, the plant connects to `connect`. The
/// environment (`FUZZLOOP_ZENOH_*`, read by fuzzloop-transport) overrides each key.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSection {
    /// `peer` (default) or `client`.
    pub mode: ZenohMode,
    /// Where the controller listens (`["tcp/0.0.0.0:7447"]`); absent: `tcp/127.0.0.1:<port>`, the
    /// port derived from the loop name.
    pub listen: Option<Vec<String>>,
    /// Where the plant connects; absent: the controller's default endpoint on this host.
    pub connect: Option<Vec<String>>,
    /// A zenoh config file (JSON5) whose settings are the base; fuzzloop's keys are applied on
    /// top. Relative to the working directory.
    pub config: Option<PathBuf>,
}

impl ZenohSection {
    /// Checks the endpoints' syntax (each names its field: `zenoh.listen[0]`) and that the
    /// zenoh config file exists.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, list) in [
            ("zenoh.listen", &self.listen),
            ("zenoh.connect", &self.connect),
        ] {
            if let Some(list) = list {
                check_endpoints(key, list)?;
            }
        }
        if let Some(p) = &self.config
            && !p.is_file()
        {
            return Err(ConfigError::invalid(
                "zenoh.config",
                format!("{}: no such file", p.display()),
            ));
        }
        Ok(())
    }
}

/// Checks a list of zenoh endpoints; errors name `field[i]` (`zenoh.listen[1]`, or the
/// environment variable's name).
pub fn check_endpoints(field: &str, list: &[String]) -> Result<(), ConfigError> {
    if list.is_empty() {
        return Err(ConfigError::invalid(
            field,
            "must list at least one endpoint (`tcp/<host>:<port>`)",
        ));
    }
    for (i, e) in list.iter().enumerate() {
        check_endpoint(e).map_err(|m| ConfigError::invalid(format!("{field}[{i}]"), m))?;
    }
    Ok(())
}

/// Checks one zenoh endpoint, `<protocol>/<address>` (with optional `?metadata` and
/// `#config` parts): a protocol fuzzloop is built with, and for `tcp`/`tls` a `host:port`.
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some((proto, rest)) = e.split_once('/') else {
        return Err(format!(
            "`{e}` is not an endpoint: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
        ));
    };
    if !ZENOH_PROTOCOLS.contains(&proto) {
        return Err(format!(
            "`{e}`: protocol `{proto}` is not built in (expected one of {})",
            ZENOH_PROTOCOLS.join(", ")
        ));
    }
    let addr = rest.split(['?', '#']).next().unwrap_or("");
    if addr.is_empty() {
        return Err(format!("`{e}`: the address after `{proto}/` is empty"));
    }
    if proto == "unixsock-stream" {
        return Ok(());
    }
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Err(format!("`{e}`: expected {proto}/<host>:<port>"));
    };
    if host.is_empty() || host == "[]" {
        return Err(format!("`{e}`: the host is empty"));
    }
    if port.parse::<u16>().is_err() {
        return Err(format!(
            "`{e}`: the port `{port}` is not a number in 0..=65535"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_is_a_file_or_a_built_in() {
        assert_eq!(
            ConfigSource::choose(None, None).unwrap(),
            ConfigSource::Builtin("example1")
        );
        let b = ConfigSource::choose(None, Some(2)).unwrap();
        assert_eq!(
            (b.label(), b.example()),
            ("example2".into(), Some("example2".into()))
        );
        assert!(b.text().unwrap().contains("name = \"example2\""));
        let e = ConfigSource::choose(None, Some(7)).unwrap_err();
        assert_eq!(e.field(), Some("--example"));
        let f = ConfigSource::choose(Some(Path::new("/nonexistent/x.toml")), Some(1)).unwrap();
        assert_eq!(
            (f.label(), f.example()),
            ("/nonexistent/x.toml".into(), None)
        );
        assert!(
            f.text()
                .unwrap_err()
                .to_string()
                .contains("/nonexistent/x.toml")
        );
    }

    #[test]
    fn overrides_apply_and_name_their_flag() {
        let run = RunConfig::default();
        let lp = LoopConfig::default();
        let r = Overrides::default().apply(&run, &lp).unwrap();
        assert_eq!((r.ticks, r.loop_cfg.name.as_str()), (20_000, "fuzzloop"));
        let o = Overrides {
            period: Some(Duration::from_micros(500)),
            duration: Some(Duration::from_secs(2)),
            loop_name: Some("bench-7".into()),
            wait: Some(WaitStrategy::Spin),
        };
        let r = o.apply(&run, &lp).unwrap();
        assert_eq!(
            (r.ticks, r.loop_cfg.name.as_str(), r.loop_cfg.wait),
            (4_000, "bench-7", WaitStrategy::Spin)
        );
        let field = |o: Overrides| o.apply(&run, &lp).unwrap_err().field().map(String::from);
        let name = |n: &str| Overrides {
            loop_name: Some(n.into()),
            ..Default::default()
        };
        assert_eq!(field(name("a/b")).as_deref(), Some("--loop-name"));
        assert_eq!(field(name("")).as_deref(), Some("--loop-name"));
        let long = Overrides {
            period: Some(Duration::from_secs(30)),
            ..Default::default()
        };
        assert_eq!(field(long).as_deref(), Some("--period"));
        let short = Overrides {
            period: Some(Duration::from_secs(1)),
            duration: Some(Duration::from_millis(1)),
            ..Default::default()
        };
        assert_eq!(field(short).as_deref(), Some("--duration"));
    }

    #[test]
    fn the_late_policy_and_the_delay_feed_are_named_values() {
        type Opaque = ConfigFile<toml::Value, toml::Value, toml::Value>;
        let with = |v: &str| {
            Opaque::from_toml(&format!(
                "name = \"t\"\n[loop]\n{v}\n[reference]\n[controller]\n[plant]\n"
            ))
        };
        let d = with("").unwrap().loop_;
        assert_eq!(
            (d.late_policy, d.delay_feed),
            (LatePolicy::Discard, DelayFeed::Own)
        );
        let l = with("late_policy = \"apply-next\"\ndelay_feed = \"applied\"")
            .unwrap()
            .loop_;
        assert_eq!(
            (l.late_policy, l.delay_feed),
            (LatePolicy::ApplyNext, DelayFeed::Applied)
        );
        assert_eq!(
            (l.late_policy.to_string(), l.delay_feed.to_string()),
            ("apply-next".into(), "applied".into())
        );
        for bad in ["late_policy = \"next\"", "delay_feed = \"delayed\""] {
            let e = with(bad).unwrap_err().to_string();
            assert!(
                e.contains("late_policy") || e.contains("delay_feed"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn pm_qos_is_a_number_of_us_or_off_and_bad_values_name_the_field() {
        type Opaque = ConfigFile<toml::Value, toml::Value, toml::Value>;
        let with = |v: &str| {
            Opaque::from_toml(&format!(
                "name = \"t\"\n[loop]\n{v}\n[reference]\n[controller]\n[plant]\n"
            ))
        };
        assert_eq!(with("").unwrap().loop_.pm_qos_us, PmQos::Us(0), "default 0");
        assert_eq!(
            with("pm_qos_us = \"off\"").unwrap().loop_.pm_qos_us,
            PmQos::Off
        );
        assert_eq!(
            with("pm_qos_us = 25").unwrap().loop_.pm_qos_us,
            PmQos::Us(25)
        );
        let e = with("pm_qos_us = -3").unwrap_err();
        assert_eq!(e.field(), Some("loop.pm_qos_us"));
        assert!(e.to_string().contains("got -3"), "{e}");
        for bad in ["\"on\"", "2.5", "\"0\""] {
            let e = with(&format!("pm_qos_us = {bad}")).unwrap_err().to_string();
            assert!(e.contains("pm_qos_us") && e.contains("off"), "{bad}: {e}");
        }
        assert_eq!(with("").unwrap().loop_.timer_slack, Duration::from_nanos(1));
        assert_eq!(
            with("timer_slack = \"50us\"").unwrap().loop_.timer_slack,
            Duration::from_micros(50)
        );
        let e = with("timer_slack = \"2s\"").unwrap_err();
        assert_eq!(e.field(), Some("loop.timer_slack"));
    }

    #[test]
    fn lockstep_and_transport_default_and_a_table_parses_as_the_text_does() {
        type Opaque = ConfigFile<toml::Value, toml::Value, toml::Value>;
        let text = "name = \"t\"\n[reference]\n[controller]\n[plant]\n";
        let f = Opaque::from_toml(text).unwrap();
        assert!(!f.run.lockstep);
        assert_eq!(f.loop_.transport, "iceoryx2");
        let mut table: toml::Table = text.parse().unwrap();
        table.insert(
            "run".into(),
            toml::Value::Table(toml::Table::from_iter([("lockstep".into(), true.into())])),
        );
        table.insert(
            "loop".into(),
            toml::Value::Table(toml::Table::from_iter([
                ("transport".into(), "udp".into()),
                ("name".into(), "a/b".into()),
            ])),
        );
        let e = Opaque::from_table(table.clone()).unwrap_err();
        assert_eq!(e.field(), Some("loop.name"), "validated like the text");
        table["loop"]
            .as_table_mut()
            .unwrap()
            .insert("name".into(), "ok".into());
        let f = Opaque::from_table(table.clone()).unwrap();
        assert!(f.run.lockstep);
        assert_eq!(f.loop_.transport, "udp");
        table["run"]
            .as_table_mut()
            .unwrap()
            .insert("perod".into(), "1ms".into());
        let e = Opaque::from_table(table).unwrap_err().to_string();
        assert!(e.contains("`perod`") && e.contains("in `run`"), "{e}");
    }

    #[test]
    fn the_zenoh_table_defaults_and_its_endpoints_are_checked() {
        type Opaque = ConfigFile<toml::Value, toml::Value, toml::Value>;
        let with = |v: &str| {
            Opaque::from_toml(&format!(
                "name = \"t\"\n[reference]\n[controller]\n[plant]\n[zenoh]\n{v}\n"
            ))
        };
        let d = with("").unwrap().zenoh;
        assert_eq!(d, ZenohSection::default());
        assert_eq!(d.mode, ZenohMode::Peer);
        let z = with(
            "mode = \"client\"\nlisten = [\"tcp/0.0.0.0:7447\", \"tls/[::]:7448\"]\nconnect = [\"unixsock-stream//tmp/z.sock\"]",
        )
        .unwrap()
        .zenoh;
        assert_eq!(z.mode, ZenohMode::Client);
        assert_eq!(z.listen.as_ref().map(Vec::len), Some(2));
        for (bad, field) in [
            ("listen = [\"tcp/127.0.0.1\"]", "zenoh.listen[0]"),
            (
                "listen = [\"tcp/127.0.0.1:1\", \"udp/1.2.3.4:5\"]",
                "zenoh.listen[1]",
            ),
            ("connect = [\"127.0.0.1:7447\"]", "zenoh.connect[0]"),
            ("connect = [\"tcp/h:99999\"]", "zenoh.connect[0]"),
            ("connect = []", "zenoh.connect"),
            ("config = \"/nonexistent/z.json5\"", "zenoh.config"),
        ] {
            let e = with(bad).unwrap_err();
            assert_eq!(e.field(), Some(field), "{bad}: {e}");
        }
        let e = with("mode = \"router\"").unwrap_err().to_string();
        assert!(e.contains("mode"), "{e}");
        let e = with("listn = []").unwrap_err().to_string();
        assert!(e.contains("listn"), "{e}");
        assert_eq!("client".parse::<ZenohMode>(), Ok(ZenohMode::Client));
        assert!("x".parse::<ZenohMode>().is_err());
    }
}
