//! The plant node: a [`crate::plant::PlantSim`] closed over IPC with a controller.
//!
//! `plant-daemon` is [`run`] on its parsed command line. The node owns the clock. In order:
//!
//! 1. **Set-up** ([`cli`]): read the config (`--config FILE` or `--example N`, default Example 1),
//!    apply `--period`, `--duration`, `--loop-name`; build the plant. A bad value exits with 2 and
//!    a message naming the field.
//! 2. **Transport, pin and RT**: open the `--transport` (iceoryx2, the default: the node and
//!    every service of loop `loop.name`; or UDP / Unix datagram sockets,
//!    `fuzzloop_transport::select`) — a second plant on the loop is refused here, before it
//!    touches the loop's core; then pin the loop thread to `loop.plant_core` and ask for the
//!    opt-in RT settings (`loop.fifo_priority`, `loop.mlockall`; refusals are reported in
//!    `plant.json`'s `rt`, never fatal); install the SIGINT/SIGTERM handler, and allocate
//!    everything the loop touches.
//! 3. **Handshake** ([`handshake`]): draw a random `run_id`, publish the descriptor (re-published
//!    every 100 ms until a controller answers). A refusal stops the node with exit 3 and
//!    `aborted.reason = "protocol_mismatch: ..."`; the loop does not start. After an accepted
//!    hello the clock starts at now + 10 periods (at least 2 ms).
//! 4. **The loop** ([`tick`]): real time or `--lockstep`.
//! 5. **Files** ([`files`]): `plant.csv`, `plant.hlog`, `plant.json` in `--out DIR`, written after
//!    the loop, also when it stopped early. The last line on stdout is `wrote <dir>`.
//!
//! Exit codes (contract.md): 0 finished (also after SIGINT/SIGTERM: a clean stop), 2 bad command
//! line or config, 3 stopped early (handshake refused, controller gone in lockstep, a state
//! non-finite or beyond `run.bound`), 1 anything else (the transport could not be set up, another
//! plant runs on the loop, files could not be written).

pub mod cli;
pub mod files;
pub mod handshake;
pub mod tick;

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

use fuzzloop_rt::affinity::enter_loop_thread;
use fuzzloop_rt::clock::{duration_ns, monotonic_ns};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::latency::IntervalLogOptions;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::PlantTransport;

pub use cli::{PlantArgs, PlantSettings};
use files::{Aborted, PlantSummary};
use handshake::HandshakeEnd;
use tick::{LoopEnd, LoopTiming, PLANT_PHASES, PlantLoop};

use crate::plant::PlantSim;

/// The exit codes of contract.md.
pub use fuzzloop_rt::exit;

/// Why the node could not run (shared with the other daemon).
pub type PlantNodeError = fuzzloop_transport::node::NodeError;

/// Runs the plant node and returns the process exit code; errors are printed to stderr.
pub fn run(args: &PlantArgs) -> ExitCode {
    fuzzloop_transport::node::run_daemon("plant-daemon", || run_node(args))
}

/// The node, from parsed arguments to written files. Returns the exit code of a run that got as
/// far as the transport.
pub fn run_node(args: &PlantArgs) -> Result<u8, PlantNodeError> {
    let s = PlantSettings::from_args(args)?;
    let plant: PlantSim = crate::config::build_plant(&s.plant)?;
    let period_ns = duration_ns(s.period);
    let budget_ns = ((s.loop_cfg.command_deadline * period_ns as f64).round() as u64)
        .clamp(1, period_ns.saturating_sub(1).max(1));
    // Checks the dimensions against the protocol before anything is opened.
    handshake::descriptor(
        &plant,
        0,
        period_ns,
        budget_ns,
        s.loop_cfg.watchdog_ticks,
        s.lockstep,
    )?;
    fuzzloop_transport::node::create_out_dir(&s.out)?;

    // The printer thread first, so that it does not inherit the loop thread's core.
    let board = StatusBoard::new(&PLANT_PHASES);
    let printer = board.spawn_printer(Duration::from_millis(250))?;

    let wait = if s.lockstep {
        WaitStrategy::Blocking
    } else {
        s.loop_cfg.wait
    };
    // `--transport`: iceoryx2 (its options from the environment), UDP or Unix datagrams.
    let mut transport = fuzzloop_transport::select::open_plant(
        args.common.transport,
        &s.loop_cfg.name,
        wait == WaitStrategy::Blocking,
    )?;

    // Pin and RT only now: a daemon refused by the transport (another plant on the loop)
    // never touched the loop's core.
    let core = s.loop_cfg.plant_core;
    let rt = enter_loop_thread(
        core,
        "loop.plant_core",
        s.loop_cfg.fifo_priority,
        s.loop_cfg.mlockall,
    )?;
    for r in &rt.refused {
        eprintln!("plant-daemon: {r}");
    }
    // After the iceoryx2 node, so that ours are the handlers in place.
    let stop = Shutdown::install()?;

    let run_id = fuzzloop_rt::process::random_u64();
    let d = handshake::descriptor(
        &plant,
        run_id,
        period_ns,
        budget_ns,
        s.loop_cfg.watchdog_ticks,
        s.lockstep,
    )?;
    let model = plant.model().name().to_string();
    let state_names = plant.state_names();
    let mut lp = PlantLoop::new(
        plant,
        run_id,
        s.ticks,
        s.period.as_secs_f64(),
        s.bound,
        board,
    )?;
    let wall0 = monotonic_ns();

    eprintln!(
        "plant-daemon: {model} on loop `{}`, run {run_id:#018x}, {} ticks of {} ({}), core {core}; waiting for a controller",
        s.loop_cfg.name,
        s.ticks,
        fuzzloop_rt::duration::format_duration(s.period),
        s.mode()
    );
    let (end, wall_start) = match handshake::run(&mut transport, &d, &stop, &s.loop_cfg.name)? {
        HandshakeEnd::Refused(m) => {
            eprintln!("plant-daemon: {m}");
            (
                LoopEnd::Aborted(Aborted {
                    reason: format!("protocol_mismatch: {m}"),
                    t_s: 0.0,
                }),
                SystemTime::now(),
            )
        }
        HandshakeEnd::Stopped => (LoopEnd::Stopped, SystemTime::now()),
        HandshakeEnd::Accepted(h) => {
            let lead_ns = (10 * period_ns).max(2_000_000);
            let first_ns = monotonic_ns() + lead_ns;
            eprintln!(
                "plant-daemon: accepted by controller {:#018x}; tick 0 in {} ms",
                h.controller_id,
                lead_ns / 1_000_000
            );
            let wall_start = SystemTime::now() + Duration::from_nanos(lead_ns);
            lp.note_controller(h.controller_id);
            // The watchdog (issue 6): K from the descriptor (0 in lockstep: off).
            lp.set_watchdog(d.watchdog_ticks, s.loop_cfg.safe_command, d);
            let end = if s.lockstep {
                lp.run_lockstep(&mut transport, period_ns, &stop)?
            } else {
                let timing = LoopTiming {
                    period_ns,
                    command_budget_ns: budget_ns,
                    spin_window_ns: duration_ns(s.loop_cfg.spin_window),
                    wait,
                };
                lp.run_realtime(&mut transport, &timing, first_ns, &stop)?
            };
            (end, wall_start)
        }
    };
    // A watchdog trip's question about the controller may still be in flight: wait for it.
    lp.settle(&mut transport)?;
    let wall_s = (monotonic_ns() - wall0) as f64 * 1e-9;
    let cpu = fuzzloop_rt::process::cpu_times();
    let transport_name = transport.name();
    // A telemetry sample not yet taken is lost with its publisher: give a recorder (`fuzzloop
    // run --plant external`) a moment to drain the last ones (PROTOCOL.md section 8).
    std::thread::sleep(Duration::from_millis(50));
    // Drop the iceoryx2 objects now, so that no shared-memory files outlive the loop.
    drop(transport);
    printer.stop();

    let aborted = match &end {
        LoopEnd::Aborted(a) => Some(a.clone()),
        _ => None,
    };
    if let Some(a) = &aborted {
        eprintln!(
            "plant-daemon: stopped early at t = {} s: {}",
            a.t_s, a.reason
        );
    }
    let summary = PlantSummary {
        role: "plant",
        run_id,
        mode: s.mode(),
        ticks: lp.rows.len() as u64,
        ticks_planned: s.ticks,
        period_s: s.period.as_secs_f64(),
        late_commands: lp.late_commands,
        overruns: lp.overruns,
        stale_commands: lp.stale_commands,
        rejected: lp.rejected.map(),
        latency_ns: lp.latency.percentiles(),
        rt,
        cpu_s: cpu,
        wall_s,
        faults: lp.faults(),
        watchdog: lp.watchdog_report(),
        controller_ids: lp.controller_ids[..lp.n_controllers].to_vec(),
        aborted,
        plant: model,
        config: s.config_label.clone(),
        loop_name: s.loop_cfg.name.clone(),
        transport: transport_name,
        wait: wait.to_string(),
        late_tolerance_ns: tick::LATE_TOLERANCE_NS,
        recording_bytes_per_tick: (lp.rows.bytes_per_row() + lp.latency.bytes_per_tick()) as u64,
        stopped_by: stop.signal_name().map(str::to_string),
    };
    write_outputs(&s, &lp, &summary, &state_names, wall_start)?;
    eprintln!(
        "plant-daemon: {} ticks, {} late commands, {} overruns, {} stale, {} rejected",
        summary.ticks,
        summary.late_commands,
        summary.overruns,
        summary.stale_commands,
        lp.rejected.total()
    );
    println!("wrote {}", s.out.display());
    Ok(if summary.aborted.is_some() {
        exit::STOPPED_EARLY
    } else {
        exit::OK
    })
}

fn write_outputs(
    s: &PlantSettings,
    lp: &PlantLoop,
    summary: &PlantSummary,
    state_names: &[String],
    wall_start: SystemTime,
) -> Result<(), PlantNodeError> {
    let dir: &Path = &s.out;
    files::write_file(&dir.join("plant.csv"), |w| {
        lp.rows.write_csv(w, state_names)
    })?;
    let mut opts = IntervalLogOptions::new(lp.start_ns);
    opts.wall_start = Some(wall_start);
    opts.comments.push(format!(
        "plant-daemon, config {}, loop {}, run {:#018x}, mode {}",
        s.config_label, s.loop_cfg.name, lp.run_id, summary.mode
    ));
    lp.latency
        .write_interval_log_file(&dir.join("plant.hlog"), &opts)?;
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    files::write_file(&dir.join("plant.json"), |w| writeln!(w, "{json}"))?;
    Ok(())
}
