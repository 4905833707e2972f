//! The controller node: the pure [`Controller`](crate::control::Controller) closed over IPC with a
//! plant.
//!
//! `controller-daemon` is [`run`] on its parsed command line. In order:
//!
//! 1. **Set-up** ([`cli`]): read the config (`--config FILE` or `--example N`, default Example 1),
//!    apply `--period`, `--duration`, `--loop-name`, `--wait`; build the controller. A bad value
//!    exits with 2 and a message naming the field.
//! 2. **Transport, pin and RT**: open the `--transport` (iceoryx2 by default, or UDP / Unix
//!    datagram sockets; every port, the data ports included, before any hello) — a second
//!    controller on the loop is refused here, before it touches the loop's core; then pin the
//!    loop thread to `loop.controller_core` and ask for the opt-in RT settings (refusals reported
//!    in `controller.json`'s `rt`, never fatal); install the SIGINT/SIGTERM handler; allocate
//!    everything the loop touches.
//! 3. **Handshake** ([`handshake`]): wait up to `--plant-timeout` for a plant's descriptor (exit
//!    3, `plant_timeout: ...`, when none comes), check it against the config and answer. A
//!    mismatch is refused with one message on both sides, exit 3 with `aborted.reason =
//!    "protocol_mismatch: ..."`; the loop does not start.
//! 4. **The loop** ([`tick`]), until the plant's LAST sample, SIGINT/SIGTERM, or the plant is gone
//!    (exit 3, `plant_gone: ...`).
//! 5. **Files** ([`files`]): `controller.csv`, `controller.hlog`, `controller.json` in `--out DIR`,
//!    written after the loop, also when it stopped early. The last line on stdout is
//!    `wrote <dir>`.
//!
//! Exit codes (contract.md): 0 finished (also after SIGINT/SIGTERM), 2 bad command line or
//! config, 3 stopped early, 1 anything else (the transport could not be set up, another
//! controller runs on the loop, files could not be written).

pub mod cli;
pub mod files;
pub mod handshake;
pub mod tick;

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

use fuzzloop_protocol::handshake::Expected;
use fuzzloop_protocol::plant_to_controller::DESCRIPTOR_FLAG_LOCKSTEP;
use fuzzloop_protocol::{MAX_INPUTS, MAX_OUTPUTS};
use fuzzloop_rt::affinity::enter_loop_thread;
use fuzzloop_rt::clock::{duration_ns, monotonic_ns};
use fuzzloop_rt::config::{ConfigError, WaitStrategy};
use fuzzloop_rt::latency::IntervalLogOptions;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::ControllerTransport;

pub use cli::{ControllerArgs, ControllerSettings};
use files::{Aborted, ControllerSummary};
use handshake::HandshakeEnd;
use tick::{CONTROLLER_PHASES, ControllerLoop, LoopEnd, LoopSetup};

/// The exit codes of contract.md.
pub use fuzzloop_rt::exit;

/// Why the node could not run (shared with the other daemon).
pub type ControllerNodeError = fuzzloop_transport::node::NodeError;

/// Runs the controller node and returns the process exit code; errors are printed to stderr.
pub fn run(args: &ControllerArgs) -> ExitCode {
    fuzzloop_transport::node::run_daemon("controller-daemon", || run_node(args))
}

/// The node, from parsed arguments to written files. Returns the exit code of a run that got as
/// far as the transport.
pub fn run_node(args: &ControllerArgs) -> Result<u8, ControllerNodeError> {
    let s = ControllerSettings::from_args(args)?;
    let (controller, state_names) = s.build()?;
    let n = controller.n();
    if n > MAX_OUTPUTS.min(MAX_INPUTS) {
        return Err(ConfigError::invalid(
            "controller.subsystem",
            format!("{n} subsystems; the protocol carries at most {MAX_OUTPUTS} outputs and {MAX_INPUTS} inputs"),
        )
        .into());
    }
    let period_ns = duration_ns(s.period);
    let expected = Expected::new(n as u32, n as u32, period_ns);
    fuzzloop_transport::node::create_out_dir(&s.out)?;

    // The printer thread first, so that it does not inherit the loop thread's core.
    let board = StatusBoard::new(&CONTROLLER_PHASES);
    let printer = board.spawn_printer(Duration::from_millis(250))?;

    let listen = s.lockstep || s.loop_cfg.wait == WaitStrategy::Blocking;
    // `--transport`: iceoryx2 (its options from the environment), UDP or Unix datagrams.
    let mut transport = fuzzloop_transport::select::open_controller(
        args.common.transport,
        &s.loop_cfg.name,
        listen,
    )?;

    // Pin and RT only now: a daemon refused by the transport (another controller on the loop)
    // never touched the loop's core.
    let core = s.loop_cfg.controller_core;
    let rt = enter_loop_thread(
        core,
        "loop.controller_core",
        s.loop_cfg.fifo_priority,
        s.loop_cfg.mlockall,
    )?;
    for r in &rt.refused {
        eprintln!("controller-daemon: {r}");
    }
    let stop = Shutdown::install()?;

    let controller_id = fuzzloop_rt::process::random_u64();
    let method = controller.method().to_string();
    let orders = controller.orders().to_vec();
    // Room for the run's ticks, and a margin for a plant that runs a little longer.
    let capacity = s.ticks + s.ticks / 10 + 16;
    let mut lp = ControllerLoop::new(
        controller,
        state_names,
        s.bound,
        capacity,
        s.period.as_secs_f64(),
        board,
    )?;
    let wall0 = monotonic_ns();
    eprintln!(
        "controller-daemon: {} ({method}) on loop `{}`, wait {}, core {core}; waiting for a plant (up to {})",
        s.name,
        s.loop_cfg.name,
        s.loop_cfg.wait,
        fuzzloop_rt::duration::format_duration(s.plant_timeout)
    );
    let mut run_id = 0;
    let mut plant_name = None;
    let mut mode = if s.lockstep { "lockstep" } else { "run" };
    let hs = handshake::run(
        &mut transport,
        &expected,
        controller_id,
        s.plant_timeout,
        &stop,
        &s.loop_cfg.name,
    )?;
    let end = match hs {
        HandshakeEnd::Stopped => LoopEnd::Stopped,
        HandshakeEnd::TimedOut => {
            let reason = format!(
                "plant_timeout: no plant announced itself on loop `{}` within {} (is the plant, plant-daemon or your own, running with the same loop name and the same FUZZLOOP_IOX_PREFIX / FUZZLOOP_IOX_ROOT? see protocol/PROTOCOL.md)",
                s.loop_cfg.name,
                fuzzloop_rt::duration::format_duration(s.plant_timeout)
            );
            LoopEnd::Aborted(Aborted { reason, t_s: 0.0 })
        }
        HandshakeEnd::Refused(d, m) => {
            run_id = d.run_id;
            plant_name = d.name().map(str::to_string);
            eprintln!("controller-daemon: {m}");
            // Linger until the plant has read the refusal and left (at most 2 s).
            let until = monotonic_ns() + 2_000_000_000;
            while monotonic_ns() < until && transport.peer_present()? && !stop.requested() {
                std::thread::sleep(Duration::from_millis(5));
            }
            LoopEnd::Aborted(Aborted {
                reason: format!("protocol_mismatch: {m}"),
                t_s: 0.0,
            })
        }
        HandshakeEnd::Accepted(d, hello) => {
            run_id = d.run_id;
            plant_name = d.name().map(str::to_string);
            let lockstep = d.flags & DESCRIPTOR_FLAG_LOCKSTEP != 0;
            if lockstep != s.lockstep {
                eprintln!(
                    "controller-daemon: note: the plant runs {}; following it",
                    if lockstep {
                        "in lockstep"
                    } else {
                        "in real time"
                    }
                );
            }
            mode = if lockstep { "lockstep" } else { "run" };
            eprintln!(
                "controller-daemon: accepted plant `{}`, run {:#018x}",
                plant_name.as_deref().unwrap_or("?"),
                d.run_id
            );
            let setup = LoopSetup {
                descriptor: d,
                hello,
                lockstep,
                wait: s.loop_cfg.wait,
                spin_window_ns: duration_ns(s.loop_cfg.spin_window),
                plant_timeout_ns: duration_ns(s.plant_timeout),
            };
            // The watchdog (issue 6): K periods without a sample freeze the adaptation; a new
            // plant must match what the handshake checked. Off in lockstep.
            lp.set_watchdog(s.loop_cfg.watchdog_ticks, expected, controller_id);
            lp.run(&mut transport, &setup, &stop)?
        }
    };
    // A watchdog trip's question about the plant may still be in flight: wait for it.
    lp.settle(&mut transport)?;
    let end_ns = monotonic_ns();
    let cpu = fuzzloop_rt::process::cpu_times();
    let transport_name = transport.name();
    // Drop the iceoryx2 objects now, so that no shared-memory files outlive the loop.
    drop(transport);
    printer.stop();

    let wall_s = (end_ns - wall0) as f64 * 1e-9;
    // CPU over the loop only: the handshake's waiting is excluded (approximately: the CPU used
    // before the first sample is small, a poll per millisecond).
    let loop_s = if lp.first_recv_ns > 0 {
        (end_ns - lp.first_recv_ns) as f64 * 1e-9
    } else {
        wall_s
    };
    let aborted = match &end {
        LoopEnd::Aborted(a) => Some(a.clone()),
        _ => None,
    };
    if let Some(a) = &aborted {
        eprintln!(
            "controller-daemon: stopped early at t = {} s: {}",
            a.t_s, a.reason
        );
    }
    // After a new plant was picked up, the summary's run is the latest.
    if let Some(&latest) = lp.run_ids().last() {
        run_id = latest;
    }
    let summary = ControllerSummary {
        role: "controller",
        run_id,
        run_ids: lp.run_ids().to_vec(),
        controller_id,
        mode,
        ticks: lp.rows.len() as u64,
        period_s: s.period.as_secs_f64(),
        late_commands: lp.late_commands,
        overruns: lp.skipped,
        superseded: lp.superseded,
        rejected: lp.rejected.map(),
        latency_ns: lp.latency.percentiles(),
        rt,
        cpu_s: cpu,
        wall_s,
        cpu_pct: if loop_s > 0.0 {
            100.0 * cpu.total() / loop_s
        } else {
            0.0
        },
        faults: lp.faults(),
        watchdog: lp.watchdog_report(),
        aborted,
        method,
        plant: plant_name,
        config: s.config_label.clone(),
        loop_name: s.loop_cfg.name.clone(),
        transport: transport_name,
        wait: if mode == "lockstep" {
            WaitStrategy::Blocking.to_string()
        } else {
            s.loop_cfg.wait.to_string()
        },
        rows_dropped: lp.rows.dropped(),
        recording_bytes_per_tick: (lp.rows.bytes_per_row() + lp.latency.bytes_per_tick()) as u64,
        stopped_by: stop.signal_name().map(str::to_string),
    };
    write_outputs(&s, &lp, &summary, &orders)?;
    eprintln!(
        "controller-daemon: {} samples answered, {} rejected, {} skipped, CPU {:.1} %",
        summary.ticks,
        lp.rejected.total(),
        summary.overruns,
        summary.cpu_pct
    );
    println!("wrote {}", s.out.display());
    Ok(if summary.aborted.is_some() {
        exit::STOPPED_EARLY
    } else {
        exit::OK
    })
}

fn write_outputs(
    s: &ControllerSettings,
    lp: &ControllerLoop,
    summary: &ControllerSummary,
    orders: &[usize],
) -> Result<(), ControllerNodeError> {
    let dir: &Path = &s.out;
    files::write_file(&dir.join("controller.csv"), |w| {
        lp.rows.write_csv(w, orders)
    })?;
    let mut opts = IntervalLogOptions::new(lp.start_ns);
    // The wall time of the first sample's deadline, as close as the two clocks allow.
    let ago = monotonic_ns().saturating_sub(lp.start_ns);
    opts.wall_start =
        Some(SystemTime::now() - Duration::from_nanos(if lp.start_ns > 0 { ago } else { 0 }));
    opts.comments.push(format!(
        "controller-daemon, config {}, loop {}, run {:#018x}, mode {}",
        s.config_label, s.loop_cfg.name, summary.run_id, summary.mode
    ));
    lp.latency
        .write_interval_log_file(&dir.join("controller.hlog"), &opts)?;
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    files::write_file(&dir.join("controller.json"), |w| writeln!(w, "{json}"))?;
    Ok(())
}
