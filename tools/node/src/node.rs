//! The node sequence, once for both daemons, and the [`Role`] a daemon plugs into it.
//!
//! [`run`] takes a role and does, in order:
//!
//! 1. the run directory (`--out`), and the status printer thread (before pinning, so that it
//!    does not inherit the loop thread's core);
//! 2. the role's end of the transport ([`Role::open`]): a second plant or controller on the loop
//!    is refused here, before it touches the loop's core;
//! 3. the loop thread: pinned to the role's core, the opt-in RT settings, the timer slack
//!    (`loop.timer_slack`, 1 ns) and the PM QoS request (`loop.pm_qos_us`, 0 µs, held on
//!    `/dev/cpu_dma_latency` until the transport is closed); refusals are reported in the
//!    summary's `rt`, never fatal; the SIGINT/SIGTERM handler (after the iceoryx2 node, so that
//!    ours are the handlers in place);
//! 4. everything the loop touches, allocated and pre-faulted ([`LoopCore::new`]);
//! 5. the role's handshake and loop ([`Role::run`]);
//! 6. the watchdog's question about the peer, if still in flight ([`LoopCore::settle`]); the
//!    transport closed, so that no shared-memory files outlive the loop;
//! 7. the files: `<role>.csv`, `<role>.hlog`, `<role>.json` ([`crate::files`]), written also when
//!    the loop stopped early; the last line on stdout is `wrote <dir>`.
//!
//! Exit codes (contract.md): 0 finished (also after SIGINT/SIGTERM), 2 bad command line or
//! config, 3 stopped early, 1 anything else.

use std::path::PathBuf;
use std::time::{Duration, SystemTime};

use fuzzloop_faults::inject::{InjectSpec, Schedule};
use fuzzloop_faults::{Aborted, Fault};
use fuzzloop_rt::affinity::{LoopThread, RtAsk, enter_loop_thread};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::config::{ConfigError, ConfigFile, LoopConfig, WaitStrategy};
use fuzzloop_rt::exit;
use fuzzloop_rt::latency::IntervalLogOptions;
use fuzzloop_rt::out_dir::write_file;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::space::Reservation;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::select::{TransportKind, UnknownTransport};
use fuzzloop_transport::zenoh_link::ZenohOptions;
use fuzzloop_transport::{PeerState, TransportError};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::daemon::{DaemonArgs, NodeError, create_out_dir};
use crate::files;
use crate::files::{Mode, SCHEMA_VERSION, Summary};
use crate::flight;
use crate::loop_core::{CoreSpec, LoopCore, RecordAbout, Trip};

/// What both daemons resolve from their command line and config: the config file with the
/// overrides applied and checked, once. The period is integer nanoseconds from here to the maths.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The config's path or built-in name.
    pub config_label: String,
    /// The config's `name`.
    pub name: String,
    /// `[loop]`, with `--loop-name` and `--wait` applied.
    pub loop_cfg: LoopConfig,
    /// T in ns.
    pub period_ns: u64,
    /// N.
    pub ticks: u64,
    /// `run.bound`.
    pub bound: f64,
    /// `--lockstep`, or the config's `run.lockstep`.
    pub lockstep: bool,
    /// The run directory.
    pub out: PathBuf,
    /// `--force`: write over this daemon's own files in `out`.
    pub force: bool,
    /// `--transport`, or the config's `loop.transport`.
    pub transport: TransportKind,
    /// Zenoh's settings: the config's `[zenoh]` with the environment's overrides (checked only
    /// with `--transport zenoh`; the defaults otherwise).
    pub zenoh: ZenohOptions,
    /// `--inject` (empty: nothing injected).
    pub inject: InjectSpec,
    /// Its per-tick schedule at this period.
    pub schedule: Schedule,
}

impl Plan {
    /// Reads the config that `args` names (the role's sections typed `C`, `R`, `P`), applies the
    /// overrides, and returns the plan with the file. A flag overrides the file: lockstep is
    /// `lockstep` (the daemon's `--lockstep`) or the config's `run.lockstep`; the transport is
    /// `--transport` if given, else the config's `loop.transport` (checked either way, naming the
    /// field).
    pub fn load<C, R, P>(
        args: &DaemonArgs,
        lockstep: bool,
        wait: Option<WaitStrategy>,
    ) -> Result<(Plan, ConfigFile<C, R, P>), ConfigError>
    where
        C: DeserializeOwned,
        R: DeserializeOwned,
        P: DeserializeOwned,
    {
        let source = args.source()?;
        let file = ConfigFile::<C, R, P>::load(&source)?;
        let r = args.overrides(wait).apply(&file.run, &file.loop_)?;
        if let Some(w) = fuzzloop_rt::duration::tick_warning(r.duration, r.period) {
            eprintln!("{w}");
        }
        let from_config = loop_transport(&file.loop_)?;
        let lockstep = lockstep || file.run.lockstep;
        let inject = args.inject.clone().unwrap_or_default();
        virtual_time_only(&r.loop_cfg, &inject, r.period, lockstep)?;
        let transport = args.transport.unwrap_or(from_config);
        let zenoh = match transport {
            TransportKind::Zenoh => {
                ZenohOptions::from_section(&r.loop_cfg.name, &file.zenoh).with_env()?
            }
            _ => ZenohOptions::new(&r.loop_cfg.name),
        };
        let plan = Plan {
            config_label: source.label(),
            name: file.name.clone(),
            loop_cfg: r.loop_cfg,
            period_ns: fuzzloop_rt::clock::duration_ns(r.period),
            ticks: r.ticks,
            bound: file.run.bound,
            lockstep,
            out: args.out_dir(Mode::of(lockstep).name()),
            force: args.force,
            transport,
            zenoh,
            schedule: inject.schedule(r.period),
            inject,
        };
        Ok((plan, file))
    }

    /// T in seconds (the maths boundary).
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// T.
    pub fn period(&self) -> Duration {
        Duration::from_nanos(self.period_ns)
    }

    /// `run` or `lockstep`.
    pub fn mode(&self) -> Mode {
        Mode::of(self.lockstep)
    }

    /// What `--inject` did so far, for the summary (`None` without `--inject`).
    pub fn injected(&self, counts: &crate::files::Injected) -> Option<crate::files::Injected> {
        (!self.inject.is_empty()).then(|| crate::files::Injected {
            spec: self.inject.text(),
            ..counts.clone()
        })
    }

    /// How the loop waits: `blocking` in lockstep, else `loop.wait`.
    pub fn wait(&self) -> WaitStrategy {
        if self.lockstep {
            WaitStrategy::Blocking
        } else {
            self.loop_cfg.wait
        }
    }
}

/// Refuses what the daemons do not run: `delay_feed = "applied"` in any daemon run
/// (controller-daemon feeds its observer its own command; the other choice is measured in `sim`,
/// docs/tolerance.md), and, outside lockstep, injected delays longer than plant-daemon's
/// real-time delay line holds ([`fuzzloop_faults::inject::MAX_REAL_DELAY_TICKS`] periods).
/// Injected delays and `late_policy = "apply-next"` run in real time too (the delay line,
/// `plant_end.rs`). Both daemons and `fuzzloop run` ask.
pub fn virtual_time_only(
    loop_cfg: &LoopConfig,
    inject: &InjectSpec,
    period: Duration,
    lockstep: bool,
) -> Result<(), ConfigError> {
    use fuzzloop_faults::inject::{MAX_REAL_DELAY_TICKS, ReleaseQueue};
    use fuzzloop_rt::config::DelayFeed;
    if loop_cfg.delay_feed == DelayFeed::Applied {
        return Err(ConfigError::invalid(
            "loop.delay_feed",
            "\"applied\" is measured in sim only (docs/tolerance.md); the daemons feed the observer their own command (\"own\")",
        ));
    }
    let schedule = inject.schedule(period);
    if !lockstep && ReleaseQueue::new(1, &schedule).is_none() {
        return Err(ConfigError::invalid(
            "--inject",
            format!(
                "`{}`: delays of up to {:.3} s are {:.0} periods; the real-time delay line holds at most {MAX_REAL_DELAY_TICKS} (run --lockstep, or sim, has no such limit)",
                inject.text(),
                schedule.max_delay_s(),
                schedule.max_delay_s() / period.as_secs_f64()
            ),
        ));
    }
    Ok(())
}

/// The config's `loop.transport`, checked: a name the transports do not know is a
/// [`ConfigError`] naming `loop.transport` (fuzzloop-rt, which reads the field, does not know
/// them).
pub fn loop_transport(loop_cfg: &LoopConfig) -> Result<TransportKind, ConfigError> {
    loop_cfg
        .transport
        .parse()
        .map_err(|e: UnknownTransport| ConfigError::invalid("loop.transport", e.to_string()))
}

/// How a role's loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEnd {
    /// The run's last tick (plant) or the plant's LAST sample (controller).
    Finished,
    /// SIGINT/SIGTERM.
    Stopped,
    /// The peer went away or refused, or a state or command became unusable.
    Aborted(Aborted),
}

/// A daemon, as the node sequence sees it: its names, its end of the transport, its handshake
/// and loop, and what it adds to the summary file.
pub trait Role {
    /// The daemon's name in messages (`plant-daemon`).
    const DAEMON: &'static str;
    /// The role: the summary's `role` and the files' stem (`plant` → plant.csv, plant.hlog,
    /// plant.json).
    const ROLE: &'static str;
    /// The peer in messages (`controller`).
    const PEER: &'static str;
    /// The config field of the core the loop is pinned to (`loop.plant_core`).
    const CORE_FIELD: &'static str;
    /// The latency phases recorded.
    const PHASES: &'static [&'static str];
    /// The reasons a received sample is rejected (`fuzzloop_faults::reject_reasons!`).
    const REJECT_REASONS: &'static [&'static str];

    /// The role's end of the transport.
    type Link;
    /// A watchdog trip as the loop records it.
    type Trip: Trip;
    /// The role's own summary fields.
    type Fields: Serialize;
    /// A watchdog trip as the summary lists it.
    type Entry: Serialize;

    /// The resolved settings.
    fn plan(&self) -> &Plan;
    /// The core the loop thread is pinned to.
    fn core(&self) -> usize;
    /// The CSV's columns after `seq`, and its 0/1 flag columns (last).
    fn csv_header(&self) -> (Vec<String>, &'static [&'static str]);
    /// Rows to reserve.
    fn capacity(&self) -> usize;
    /// Opens the role's end of the loop.
    fn open(&self) -> Result<Self::Link, TransportError>;
    /// The handshake and the loop.
    fn run(
        &mut self,
        link: &mut Self::Link,
        core: &mut LoopCore<Self::Trip>,
        stop: &Shutdown,
    ) -> Result<LoopEnd, TransportError>;
    /// The transport's answer to a pending peer question (never blocks).
    fn poll_peer(link: &mut Self::Link) -> Result<Option<PeerState>, TransportError>;
    /// The transport's name (`iceoryx2`).
    fn link_name(link: &Self::Link) -> &'static str;
    /// Whether the link's two ends read one clock (one-way latencies mean something).
    fn link_shares_clock(link: &Self::Link) -> bool;
    /// Called after the loop, before the transport closes.
    fn before_close(&mut self, _link: &mut Self::Link) {}
    /// The plant's run id for the summary.
    fn run_id(&self) -> u64;
    /// How the loop ran (the controller follows the plant's descriptor).
    fn mode(&self) -> Mode {
        self.plan().mode()
    }
    /// The `faults` of the summary beyond the rejections: the watchdog's.
    fn watchdog_fault(&self, core: &LoopCore<Self::Trip>) -> Option<Fault>;
    /// The summary's `watchdog`: every trip kept.
    fn watchdog_entries(&self, core: &LoopCore<Self::Trip>) -> Vec<Self::Entry>;
    /// The role's own fields.
    fn fields(&self, core: &LoopCore<Self::Trip>) -> Self::Fields;
    /// What the rejected samples are, in the `bad_sample` fault (`commands rejected and never
    /// applied`).
    fn rejected_what(&self) -> &'static str;
    /// The counts of the last stderr line after the ticks (`12 late commands, 0 overruns`).
    fn final_counts(&self, core: &LoopCore<Self::Trip>) -> String;
}

/// A daemon's `main`: builds the role (a bad config exits 2), runs it ([`run`]), and maps an
/// error to its exit code after printing it.
pub fn main<R: Role>(role: impl FnOnce() -> Result<R, NodeError>) -> std::process::ExitCode {
    crate::daemon::run_daemon(R::DAEMON, || run(&mut role()?))
}

/// Everything `role`'s loop touches, allocated and pre-faulted (the node sequence's step 4; tests
/// that drive a role's loop over an in-memory transport call it too).
pub fn new_core<R: Role>(role: &R, board: StatusBoard) -> Result<LoopCore<R::Trip>, NodeError> {
    LoopCore::new(
        core_spec(role, role.csv_header(), RecordAbout::default(), None),
        board,
    )
}

/// The spec of `role`'s core; `csv` is its `csv_header()`, computed once by the caller.
fn core_spec<R: Role>(
    role: &R,
    (header, flags): (Vec<String>, &'static [&'static str]),
    about: RecordAbout,
    live: Option<(std::path::PathBuf, std::path::PathBuf)>,
) -> CoreSpec {
    CoreSpec {
        daemon: R::DAEMON,
        peer: R::PEER,
        phases: R::PHASES,
        reasons: R::REJECT_REASONS,
        header,
        flags,
        capacity: role.capacity(),
        period_s: role.plan().period_s(),
        role: R::ROLE,
        about,
        live,
    }
}

/// The room for the files written after the loop (held until then, `fuzzloop_rt::space`) and
/// the recording in memory: the flight record (tmpfs is memory) and the latency phases' raw
/// samples, all touched before tick 0.
fn prepare_recording<R: Role>(
    role: &R,
    plan: &Plan,
    about: RecordAbout,
    board: StatusBoard,
) -> Result<(Reservation, LoopCore<R::Trip>), NodeError> {
    // Room for the files written after the loop, held until then (fuzzloop_rt::space).
    let (header, flags) = role.csv_header();
    let reservation = Reservation::take(
        &plan.out,
        &files::daemon_files(
            R::ROLE,
            header.len() + flags.len(),
            R::PHASES.len(),
            role.capacity() as u64,
            role.capacity() as f64 * plan.period_s(),
        ),
    )
    .map_err(NodeError::from)?;
    // The recording, in memory: the flight record (tmpfs is memory) and the latency phases' raw
    // samples, all touched before tick 0.
    let recording = flight::record_bytes(
        header.len(),
        !flags.is_empty(),
        R::PHASES.len(),
        role.capacity() as u64,
    ) + (R::PHASES.len() * 16) as u64 * role.capacity() as u64;
    fuzzloop_rt::space::check_memory("the recording", recording).map_err(NodeError::from)?;
    let live = (flight::flight_dir(), flight::link_path(&plan.out, R::ROLE));
    let core = LoopCore::new(core_spec(role, (header, flags), about, Some(live)), board)?;
    Ok((reservation, core))
}

/// The loop thread's stack touched before the loop (see
/// [`fuzzloop_rt::memory::populate_mappings`]).
const LOOP_STACK_BYTES: usize = 256 * 1024;

/// Runs a role (see the module docs) and returns the exit code of a run that got as far as the
/// transport.
pub fn run<R: Role>(role: &mut R) -> Result<u8, NodeError> {
    let plan = role.plan().clone();
    let existed = plan.out.exists();
    crate::daemon::check_own_files(&plan.out, R::ROLE, plan.force)?;
    create_out_dir(&plan.out)?;
    // A refusal before tick 0 leaves no directory this daemon created (it is empty then).
    let refused = |e: NodeError| {
        if !existed {
            let _ = std::fs::remove_dir(&plan.out);
        }
        e
    };
    let board = StatusBoard::new(R::PHASES);
    let printer = board.spawn_printer(Duration::from_millis(250))?;

    let mut link = role.open()?;
    // Pin and RT only now: a daemon refused by the transport never touched the loop's core.
    // The PM QoS request (`pm_qos`) is held from here until the loop and the transport are
    // done; the kernel drops it when its file closes, also if this process is killed.
    let LoopThread { rt, pm_qos } =
        enter_loop_thread(role.core(), R::CORE_FIELD, &RtAsk::of(&plan.loop_cfg))?;
    for r in &rt.refused {
        eprintln!("{}: {r}", R::DAEMON);
    }
    let stop = Shutdown::install()?;
    // The flight record, live in its tmpfs with a symlink in the run directory: what the loop
    // records survives the process (crate::flight).
    let about = RecordAbout {
        config: plan.config_label.clone(),
        loop_name: plan.loop_cfg.name.clone(),
        mode: role.mode(),
        transport: R::link_name(&link).to_string(),
    };
    let (reservation, mut core) = prepare_recording(role, &plan, about, board).map_err(&refused)?;
    // Code, constants and shared segments mapped now, not by page faults in the loop.
    let populated = fuzzloop_rt::memory::populate_mappings(LOOP_STACK_BYTES);
    if populated.refused > 0 {
        eprintln!(
            "{}: {} mappings could not be populated before the loop (madvise refused); the \
             loop may take page faults on them",
            R::DAEMON,
            populated.refused
        );
    }
    let wall0 = monotonic_ns();
    let cpu0 = fuzzloop_rt::process::cpu_times();
    let end = role.run(&mut link, &mut core, &stop);
    let loop_page_faults = core
        .faults_at_tick0
        .map(|f0| fuzzloop_rt::process::thread_page_faults().since(f0));
    let end = end?;
    // A watchdog trip's question about the peer may still be in flight: wait for it.
    core.settle(|| R::poll_peer(&mut link))?;
    let end_ns = monotonic_ns();
    let cpu = fuzzloop_rt::process::cpu_times();
    let transport = R::link_name(&link);
    let shared_clock = R::link_shares_clock(&link);
    role.before_close(&mut link);
    // Drop the iceoryx2 objects now, so that no shared-memory files outlive the loop.
    drop(link);
    drop(pm_qos);
    printer.stop();

    let aborted = match end {
        LoopEnd::Aborted(a) => Some(a),
        _ => None,
    };
    if let Some(a) = &aborted {
        eprintln!(
            "{}: stopped early at t = {} s: {}",
            R::DAEMON,
            a.t_s,
            a.reason
        );
    }
    let measured = Measured {
        rt,
        cpu,
        cpu0,
        wall_ns: end_ns.saturating_sub(wall0),
        aborted,
        transport: transport.to_string(),
        stopped_by: stop.signal_name().map(str::to_string),
        loop_page_faults,
        shared_clock,
    };
    let summary = summarize(role, &plan, &core, measured);
    // Each file written into its reserved room; what is left of the room goes back after.
    write_outputs::<R>(&plan, &core, &summary)?;
    reservation.release();
    // The files hold all of it now: the live record goes.
    core.rows.record_mut().remove();
    // Every tick counted, also those past a full recording (rows_dropped).
    eprintln!(
        "{}: {} ticks{}, {}, {} rejected, CPU {:.1} %",
        R::DAEMON,
        summary.ticks + summary.rows_dropped,
        if summary.rows_dropped > 0 {
            format!(
                " ({} not recorded: the recording was full)",
                summary.rows_dropped
            )
        } else {
            String::new()
        },
        role.final_counts(&core),
        core.rejected.total(),
        summary.cpu_pct
    );
    println!("wrote {}", plan.out.display());
    Ok(if summary.aborted.is_some() {
        exit::STOPPED_EARLY
    } else {
        exit::OK
    })
}

/// What the node measured of a run, beside the loop core's own record.
struct Measured {
    rt: fuzzloop_rt::affinity::RtReport,
    cpu: fuzzloop_rt::process::CpuTimes,
    cpu0: fuzzloop_rt::process::CpuTimes,
    wall_ns: u64,
    aborted: Option<Aborted>,
    transport: String,
    stopped_by: Option<String>,
    loop_page_faults: Option<fuzzloop_rt::process::PageFaults>,
    /// Whether the link shows that both ends read one clock (not over zenoh).
    shared_clock: bool,
}

/// The latency phases that subtract a peer's stamp from ours: `null` in the summary when the
/// clocks are not shared.
pub const ONE_WAY_PHASES: [&str; 2] = ["y_oneway", "v_oneway"];

/// The daemon's summary file (`<role>.json`) of a finished run.
fn summarize<R: Role>(
    role: &R,
    plan: &Plan,
    core: &LoopCore<R::Trip>,
    m: Measured,
) -> Summary<R::Fields, R::Entry> {
    let wall_s = m.wall_ns as f64 * 1e-9;
    // CPU over the handshake and the loop, both measured over the same span (the setup before
    // it, which a very short run would otherwise divide by its few milliseconds, is not in it).
    let cpu_loop_s = (m.cpu.total() - m.cpu0.total()).max(0.0);
    let mode = role.mode();
    let faults = core
        .rejected
        .fault(role.rejected_what())
        .into_iter()
        .chain(role.watchdog_fault(core))
        .collect();
    Summary {
        schema_version: SCHEMA_VERSION,
        role: R::ROLE.to_string(),
        run_id: role.run_id(),
        mode,
        ticks: core.rows.len() as u64,
        period_s: plan.period_s(),
        late_commands: core.late_commands,
        overruns: core.overruns,
        rejected: core.rejected.map(),
        latency_ns: core
            .latency
            .percentiles()
            .into_iter()
            .map(|(k, p)| {
                let measured = m.shared_clock || !ONE_WAY_PHASES.contains(&k.as_str());
                (k, measured.then_some(p))
            })
            .collect(),
        rt: m.rt,
        cpu_s: m.cpu,
        wall_s,
        cpu_pct: if wall_s > 0.0 {
            100.0 * cpu_loop_s / wall_s
        } else {
            0.0
        },
        faults,
        watchdog: role.watchdog_entries(core),
        aborted: m.aborted,
        config: plan.config_label.clone(),
        loop_name: plan.loop_cfg.name.clone(),
        transport: m.transport,
        wait: if mode == Mode::Lockstep {
            WaitStrategy::Blocking.to_string()
        } else {
            plan.loop_cfg.wait.to_string()
        },
        rows_dropped: core.rows.dropped(),
        recording_bytes_per_tick: core.recording_bytes_per_tick(),
        stopped_by: m.stopped_by,
        loop_page_faults: m.loop_page_faults,
        fields: role.fields(core),
    }
}

fn write_outputs<R: Role>(
    plan: &Plan,
    core: &LoopCore<R::Trip>,
    summary: &Summary<R::Fields, R::Entry>,
) -> Result<(), NodeError> {
    let dir = &plan.out;
    let file = |ext: &str| dir.join(format!("{}.{ext}", R::ROLE));
    write_file(&file("csv"), |w| core.rows.write_csv(w))?;
    let mut opts = IntervalLogOptions::new(core.start_ns);
    // The wall time of the first deadline, as close as the two clocks allow.
    let ago = monotonic_ns().saturating_sub(core.start_ns);
    opts.wall_start = Some(
        SystemTime::now()
            .checked_sub(Duration::from_nanos(if core.start_ns > 0 {
                ago
            } else {
                0
            }))
            .unwrap_or(SystemTime::UNIX_EPOCH),
    );
    opts.comments.push(format!(
        "{}, config {}, loop {}, run {:#018x}, mode {}",
        R::DAEMON,
        plan.config_label,
        plan.loop_cfg.name,
        summary.run_id,
        summary.mode
    ));
    core.latency.write_interval_log_file(&file("hlog"), &opts)?;
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    write_file(&file("json"), |w| writeln!(w, "{json}"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    type Opaque = ConfigFile<toml::Value, toml::Value, toml::Value>;

    fn config(edit: &str) -> (std::path::PathBuf, DaemonArgs) {
        let dir = std::env::temp_dir().join(format!(
            "fuzzloop-node-plan-{}-{}",
            std::process::id(),
            edit.len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.toml");
        let text = fuzzloop_rt::builtin::example(1)
            .unwrap()
            .1
            .replace("[loop]", &format!("[loop]\n{edit}"));
        std::fs::write(&path, text).unwrap();
        let args = DaemonArgs {
            config: Some(path.clone()),
            ..Default::default()
        };
        (dir, args)
    }

    #[test]
    fn lockstep_and_transport_come_from_the_flags_or_the_config() {
        let load = |a: &DaemonArgs, lockstep| {
            Plan::load::<toml::Value, toml::Value, toml::Value>(a, lockstep, None)
        };
        let (p, _) = load(&DaemonArgs::default(), false).unwrap();
        assert_eq!((p.lockstep, p.transport), (false, TransportKind::Iceoryx2));
        assert!(load(&DaemonArgs::default(), true).unwrap().0.lockstep);

        let (dir, mut args) = config("transport = \"udp\"");
        let (p, _) = load(&args, false).unwrap();
        assert_eq!(p.transport, TransportKind::Udp, "the config's");
        args.transport = Some(TransportKind::Uds);
        assert_eq!(
            load(&args, false).unwrap().0.transport,
            TransportKind::Uds,
            "the flag's"
        );
        let _ = std::fs::remove_dir_all(&dir);

        let (dir, mut args) = config("transport = \"tcp\"");
        args.transport = Some(TransportKind::Udp);
        let e = load(&args, false).unwrap_err();
        assert_eq!(
            e.field(),
            Some("loop.transport"),
            "checked even when overridden"
        );
        assert!(e.to_string().contains("`tcp`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);

        // run.lockstep: the [run] table's key.
        let dir =
            std::env::temp_dir().join(format!("fuzzloop-node-plan-ls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.toml");
        let text = fuzzloop_rt::builtin::example(1)
            .unwrap()
            .1
            .replace("[run]", "[run]\nlockstep = true");
        std::fs::write(&path, &text).unwrap();
        assert!(Opaque::from_toml(&text).unwrap().run.lockstep);
        let args = DaemonArgs {
            config: Some(path),
            ..Default::default()
        };
        let (p, _) = load(&args, false).unwrap();
        assert_eq!((p.lockstep, p.mode()), (true, Mode::Lockstep));
        assert!(
            p.out.to_string_lossy().contains("lockstep-"),
            "{}",
            p.out.display()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
