//! The daemons' summary files, typed once: `plant.json` is a [`PlantSummary`], `controller.json` a
//! [`ControllerSummary`]. The daemons write them with these types, and `fuzzloop merge`, `run`
//! and the tests read them back with the same types, so a field renamed here is renamed for every
//! reader at once (contract.md, "Files").
//!
//! Both are a [`Summary`]: the fields every daemon writes (counts, latency percentiles, RT, CPU,
//! faults, the abort, where it ran), then the role's own ([`PlantFields`], [`ControllerFields`])
//! flattened into the same JSON object, and the watchdog's trips as the role records them
//! ([`PlantTrip`], [`ControllerLoss`]). Every file carries [`SCHEMA_VERSION`].

use std::collections::BTreeMap;
use std::path::Path;

use fuzzloop_faults::{Aborted, Fault};
use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_rt::process::CpuTimes;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The `schema_version` of plant.json and controller.json (contract.md, "JSON files").
pub const SCHEMA_VERSION: u32 = 1;

/// The files a daemon of `role` writes after its loop (`<role>.csv` of `rows` rows of
/// `csv_width` columns after `seq`, `<role>.hlog` of `phases` phases, `<role>.json`), each with
/// the bytes it can take at most, for a run of `seconds`: what it reserves before tick 0
/// ([`fuzzloop_rt::space`]).
pub fn daemon_files(
    role: &str,
    csv_width: usize,
    phases: usize,
    rows: u64,
    seconds: f64,
) -> Vec<(String, u64)> {
    use fuzzloop_rt::space;
    let [csv, hlog, json] = space::daemon_files(role);
    vec![
        (csv, space::csv_bytes(rows, csv_width)),
        (hlog, space::hlog_bytes(phases, seconds)),
        (json, space::JSON_BYTES),
    ]
}

/// The bytes of [`daemon_files`] together.
pub fn daemon_files_bytes(csv_width: usize, phases: usize, rows: u64, seconds: f64) -> u64 {
    daemon_files("", csv_width, phases, rows, seconds)
        .iter()
        .map(|f| f.1)
        .sum()
}

/// How a loop ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Real time: the plant owns the clock.
    #[default]
    Run,
    /// Lockstep: no clock, the plant waits for every command.
    Lockstep,
}

impl Mode {
    /// `run` or `lockstep`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Run => "run",
            Mode::Lockstep => "lockstep",
        }
    }

    /// Lockstep when `lockstep`.
    pub fn of(lockstep: bool) -> Self {
        if lockstep { Mode::Lockstep } else { Mode::Run }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One daemon's summary file: the fields both write, then the role's own (`F`, flattened) and
/// its watchdog trips (`W`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary<F, W> {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `"plant"` or `"controller"`.
    pub role: String,
    /// The plant's run id (the plant's own; the controller's latest accepted); 0 without one.
    pub run_id: u64,
    /// `run` or `lockstep` (the plant's descriptor decides for the controller).
    pub mode: Mode,
    /// Rows written: ticks run (plant), samples answered (controller).
    pub ticks: u64,
    /// T in seconds.
    pub period_s: f64,
    /// Late commands: ticks that held the previous command (plant, the authority); commands
    /// published after the plant's deadline (controller's view).
    pub late_commands: u64,
    /// Overruns: grid points the ticker skipped (plant, the authority); sequence numbers never
    /// received (controller's view).
    pub overruns: u64,
    /// Samples or commands rejected without being applied, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// The daemon's latency phases; a one-way phase is `null` when the transport cannot show
    /// that both ends read one clock (zenoh: the daemons may be two hosts; the round trip,
    /// `control_delay`, is on the plant's clock alone and always there).
    pub latency_ns: BTreeMap<String, Option<Percentiles>>,
    /// What was granted of the RT settings.
    pub rt: RtReport,
    /// CPU time of the process (getrusage).
    pub cpu_s: CpuTimes,
    /// Wall time from the start of the handshake to the end of the loop, in seconds.
    pub wall_s: f64,
    /// CPU time over wall time of the handshake and the loop (the setup before them excluded),
    /// in % of a core.
    pub cpu_pct: f64,
    /// Faults, one entry per kind (contract.md's `faults`).
    pub faults: Vec<Fault>,
    /// Every watchdog trip kept (the first ones and the latest).
    pub watchdog: Vec<W>,
    /// Set when the run stopped early.
    pub aborted: Option<Aborted>,
    /// The config's path or built-in name.
    pub config: String,
    /// The loop name.
    pub loop_name: String,
    /// The transport (`iceoryx2`).
    pub transport: String,
    /// How the daemon waited (`blocking` in lockstep).
    pub wait: String,
    /// Rows that did not fit the preallocated recording.
    pub rows_dropped: u64,
    /// The memory the loop's recording takes per tick, in bytes: a row plus one raw latency
    /// sample per phase, reserved and pre-faulted before the first tick.
    pub recording_bytes_per_tick: u64,
    /// The signal that stopped the run, if one did.
    pub stopped_by: Option<String>,
    /// The loop thread's page faults after tick 0 (`getrusage(RUSAGE_THREAD)`); `null` when no
    /// tick ran.
    #[serde(default)]
    pub loop_page_faults: Option<fuzzloop_rt::process::PageFaults>,
    /// The role's own fields.
    #[serde(flatten)]
    pub fields: F,
}

/// `plant.json`.
pub type PlantSummary = Summary<PlantFields, PlantTrip>;
/// `controller.json`.
pub type ControllerSummary = Summary<ControllerFields, ControllerLoss>;

/// What only plant.json has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantFields {
    /// Ticks the run was asked for.
    pub ticks_planned: u64,
    /// Commands that arrived after their tick (discarded).
    pub stale_commands: u64,
    /// The controllers that answered the descriptor, in order.
    pub controller_ids: Vec<u64>,
    /// The plant model.
    pub plant: String,
    /// The ticker's late tolerance in ns.
    pub late_tolerance_ns: u64,
    /// `loop.late_policy = "apply-next"`: ticks at which the plant applied the answer to an
    /// earlier tick (a late command, not overtaken).
    #[serde(default)]
    pub applied_late: u64,
    /// The faults `--inject` injected at this daemon (absent without `--inject`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<Injected>,
}

/// What only controller.json has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerFields {
    /// Every plant run accepted, in order (more than one after a plant was restarted).
    pub run_ids: Vec<u64>,
    /// This controller's random id (sent in its hello).
    pub controller_id: u64,
    /// Samples dropped unanswered because a newer one was already queued.
    pub superseded: u64,
    /// The controller's discretization (`semi-implicit`, `rosenbrock`).
    pub method: String,
    /// The plant's name from its descriptor.
    pub plant: Option<String>,
    /// What the gap rule did (issue 20): answers after ticks the controller never answered.
    #[serde(default)]
    pub gaps: GapCounts,
    /// Ticks on which each input's actuator limit clipped the command (only with a
    /// `[[controller.actuator]]` limit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limited_ticks: Option<Vec<u64>>,
    /// The faults `--inject` injected at this daemon (absent without `--inject`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<Injected>,
}

/// What `--inject` did at one daemon (contract.md, Additions; docs/timing-faults.md): the spec,
/// and per fault the ticks it hit. The plant injects its own stalls, the lost samples and
/// commands and the late commands; the controller its own stalls.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Injected {
    /// The spec as given (`stall-plant@4s+30ms,drop-y=0.05,seed=3`).
    pub spec: String,
    /// Ticks the plant was stalled (published nothing, read nothing).
    pub plant_stalled: u64,
    /// Ticks the controller was stalled (answered nothing).
    pub controller_stalled: u64,
    /// Output samples lost.
    pub dropped_y: u64,
    /// Commands lost.
    pub dropped_v: u64,
    /// Commands that arrived after the deadline by their injected delays (discarded).
    pub late_v: u64,
}

/// The gap rule's counts, as controller.json's `gaps` has them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GapCounts {
    /// Answers that followed a gap.
    pub answers: u64,
    /// The longest gap, in ticks.
    pub longest: u64,
    /// Gap ticks integrated (caught up) before their answers.
    pub ticks_caught_up: u64,
    /// Gaps longer than `loop.max_catchup`, not integrated (the adaptation frozen K answers).
    pub beyond_catchup: u64,
    /// Answers whose unmeasured estimates were re-aligned first (`loop.reentry = "align"`).
    pub aligned: u64,
}

/// One trip of the plant's watchdog (`controller_lost`), as plant.json's `watchdog` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantTrip {
    /// The tick from which the safe command applied.
    pub tick: u64,
    /// Its time.
    pub t_s: f64,
    /// The last tick whose command was valid.
    pub last_valid_tick: Option<u64>,
    /// Ticks from the last valid command until the safe command applied.
    pub ticks_to_safe: u64,
    /// What the transport said of the controller: `dead`, `alive`, `gone`, `unknown`.
    pub peer: String,
    /// The same, in words.
    pub peer_detail: String,
    /// The tick at which a valid command answered again.
    pub recovered_tick: Option<u64>,
}

/// One trip of the controller's watchdog (`plant_lost`), as controller.json's `watchdog` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerLoss {
    /// The tick it tripped at: the last sample's seq + K.
    pub tick: u64,
    /// Its plant time.
    pub t_s: f64,
    /// The last valid sample's seq.
    pub last_seq: u64,
    /// What the transport said of the plant: `dead`, `alive`, `gone`, `unknown`.
    pub peer: String,
    /// The same, in words.
    pub peer_detail: String,
    /// The seq of the first sample answered again.
    pub resumed_seq: Option<u64>,
    /// The run id of a new plant picked up meanwhile.
    pub picked_up_run_id: Option<u64>,
}

/// Why a summary file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// It is not there, or cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// It is not a summary of this schema.
    #[error("{path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The reason.
        source: serde_json::Error,
    },
    /// It was written by another schema version.
    #[error("{path}: schema_version {found}, this build reads {SCHEMA_VERSION}")]
    Version {
        /// The file.
        path: String,
        /// The version found.
        found: u64,
    },
}

/// Reads a summary file (`plant.json` as a [`PlantSummary`], `controller.json` as a
/// [`ControllerSummary`]), checking its schema version first.
pub fn read<F, W>(path: &Path) -> Result<Summary<F, W>, ReadError>
where
    F: DeserializeOwned,
    W: DeserializeOwned,
{
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: name.clone(),
        source,
    })?;
    from_str(&text).map_err(|e| match e {
        FromStrError::Version(found) => ReadError::Version { path: name, found },
        FromStrError::Parse(source) => ReadError::Parse { path: name, source },
    })
}

/// Why a summary's text could not be read.
#[derive(Debug)]
pub enum FromStrError {
    /// Another schema version.
    Version(u64),
    /// Not a summary.
    Parse(serde_json::Error),
}

/// Parses a summary's text, checking its schema version first.
pub fn from_str<F, W>(text: &str) -> Result<Summary<F, W>, FromStrError>
where
    F: DeserializeOwned,
    W: DeserializeOwned,
{
    #[derive(Deserialize)]
    struct Version {
        schema_version: Option<u64>,
    }
    let v: Version = serde_json::from_str(text).map_err(FromStrError::Parse)?;
    match v.schema_version {
        Some(found) if found != u64::from(SCHEMA_VERSION) => Err(FromStrError::Version(found)),
        _ => serde_json::from_str(text).map_err(FromStrError::Parse),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_faults::{AbortReason, FaultKind};

    fn plant_summary() -> PlantSummary {
        Summary {
            schema_version: SCHEMA_VERSION,
            role: "plant".into(),
            run_id: 7,
            mode: Mode::Run,
            ticks: 100,
            period_s: 1e-3,
            late_commands: 1,
            overruns: 0,
            rejected: BTreeMap::from([("non_finite".to_string(), 2)]),
            latency_ns: BTreeMap::new(),
            rt: RtReport::default(),
            cpu_s: CpuTimes::default(),
            wall_s: 0.2,
            cpu_pct: 5.0,
            faults: vec![fuzzloop_faults::fault_entry(
                FaultKind::BadSample,
                2,
                3,
                0.003,
                None,
                "x",
            )],
            watchdog: vec![PlantTrip {
                tick: 10,
                t_s: 0.01,
                last_valid_tick: Some(4),
                ticks_to_safe: 6,
                peer: "dead".into(),
                peer_detail: "dead (pid 1)".into(),
                recovered_tick: None,
            }],
            aborted: Some(Aborted::new(
                AbortReason::ControllerGone("left".into()),
                0.05,
            )),
            config: "example1".into(),
            loop_name: "l".into(),
            transport: "iceoryx2".into(),
            wait: "predict".into(),
            rows_dropped: 0,
            recording_bytes_per_tick: 120,
            stopped_by: None,
            loop_page_faults: None,
            fields: PlantFields {
                ticks_planned: 100,
                stale_commands: 0,
                controller_ids: vec![9],
                plant: "example1".into(),
                late_tolerance_ns: 5000,
                applied_late: 0,
                injected: None,
            },
        }
    }

    #[test]
    fn a_summary_reads_back_what_it_wrote_with_flat_role_fields() {
        let s = plant_summary();
        let text = serde_json::to_string_pretty(&s).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(json["schema_version"], SCHEMA_VERSION);
        assert_eq!(
            json["ticks_planned"], 100,
            "role fields are at the top level"
        );
        assert_eq!(json["mode"], "run");
        assert_eq!(json["aborted"]["reason"], "controller_gone: left");
        assert_eq!(json["faults"][0]["kind"], "bad_sample");
        let back: PlantSummary = from_str(&text).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn another_schema_version_is_refused_by_name() {
        let mut s = plant_summary();
        s.schema_version = 99;
        let text = serde_json::to_string(&s).unwrap();
        match from_str::<PlantFields, PlantTrip>(&text) {
            Err(FromStrError::Version(99)) => {}
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            from_str::<PlantFields, PlantTrip>("{\"role\": 1}"),
            Err(FromStrError::Parse(_))
        ));
    }
}
