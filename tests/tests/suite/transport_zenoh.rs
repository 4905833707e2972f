//! The zenoh transport (issue 12): `fuzzloop run --transport zenoh` on one machine with no
//! settings, lockstep over zenoh equal to `sim` to 1e-9, a second plant and a second controller
//! refused (`Busy`, exit 1, as iceoryx2 refuses them), a killed plant seen dead through its
//! liveliness token, and what the link's per-sample calls allocate.
//!
//! The loop's no-allocation rule is exempted for the zenoh link (docs/zenoh.md): zenoh allocates
//! inside every send (the payload's buffer, the routing). [`zenoh_round_trips_allocations_are_measured`]
//! measures and prints the count per sample on the loop's thread, and fails only if it grows
//! past a generous ceiling (a regression, not a rule).

use fuzzloop_faults::FaultKind;
use fuzzloop_rt::alloc_count::thread_allocations;
use fuzzloop_tests::daemon::{CoreLock, World, controller_summary, fault_of};
use fuzzloop_tests::run::{Isolation, run_to_end};
use fuzzloop_tools::runner::trace::Trace;
use fuzzloop_tools::sim::{self, SimSettings};
use std::time::{Duration, Instant};

use fuzzloop_protocol::{Command, PlantOutput, Telemetry};
use fuzzloop_transport::zenoh_link::{ZenohController, ZenohOptions, ZenohPlant};
use fuzzloop_transport::{ControllerTransport, PeerState, PlantTransport};

fn sec(s: u64) -> Duration {
    Duration::from_secs(s)
}

#[test]
fn zenoh_run_with_no_settings_exits_0_and_writes_its_files() {
    let iso = Isolation::new("zenoh_run");
    let out = iso.dir.join("out");
    let f = run_to_end(
        iso.fuzzloop_run(&[
            "--transport",
            "zenoh",
            "--duration",
            "5s",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ]),
        Duration::from_secs(120),
    );
    assert_eq!(
        f.code(),
        Some(0),
        "fuzzloop run --transport zenoh failed\nstdout:\n{}\nstderr:\n{}",
        f.stdout,
        f.stderr
    );
    for file in [
        "trace.csv",
        "report.json",
        "plant.json",
        "controller.json",
        "plant.csv",
        "controller.csv",
    ] {
        assert!(out.join(file).is_file(), "{file} missing: {}", f.stderr);
    }
    let report = fuzzloop_tests::run::read_report(&out);
    assert_eq!(report["transport"], "zenoh");
    // Across hosts there is no shared clock: the one-way figures are null, the round trip is
    // there.
    for phase in ["y_oneway", "v_oneway"] {
        assert!(
            report["latency_ns"][phase].is_null(),
            "{phase}: {}",
            report["latency_ns"]
        );
    }
    assert!(
        report["latency_ns"]["control_delay"]["count"]
            .as_u64()
            .unwrap_or(0)
            > 0,
        "{}",
        report["latency_ns"]
    );
    iso.cleanup();
}

#[test]
fn lockstep_over_zenoh_equals_sim() {
    let iso = Isolation::new("zenoh_ls");
    let out = iso.dir.join("out");
    let f = run_to_end(
        iso.fuzzloop_run(&[
            "--transport",
            "zenoh",
            "--lockstep",
            "--duration",
            "1s",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ]),
        Duration::from_secs(120),
    );
    assert_eq!(
        f.code(),
        Some(0),
        "stdout:\n{}\nstderr:\n{}",
        f.stdout,
        f.stderr
    );
    let report = fuzzloop_tests::run::read_report(&out);
    assert_eq!(report["transport"], "zenoh");
    let run = Trace::read_csv_file(&out.join("trace.csv")).expect("trace.csv");
    let cfg = sim::load_path(&out.join("config.toml")).expect("config.toml");
    let settings = SimSettings::new(&cfg.file, None, None).expect("settings");
    let sim = sim::run(&cfg, &settings).expect("sim").trace;
    assert_eq!(run.columns(), sim.columns());
    assert_eq!((run.len(), sim.len()), (1000, 1000));
    for (c, name) in run.columns().iter().enumerate() {
        for (k, (a, b)) in run.rows().zip(sim.rows()).enumerate() {
            assert!(
                (a[c] - b[c]).abs() <= 1e-9,
                "zenoh: column {name}, tick {k}: run {} vs sim {}",
                a[c],
                b[c]
            );
        }
    }
    iso.cleanup();
}

#[test]
fn a_second_plant_or_controller_over_zenoh_is_refused_and_a_killed_plant_is_seen_dead() {
    let _cores = CoreLock::take();
    let w = World::new("zsecond");
    let (po, co) = (w.out("plant"), w.out("ctl"));
    let args = [
        "--example",
        "1",
        "--duration",
        "30s",
        "--transport",
        "zenoh",
    ];
    let ctl_args = [&args[..], &["--plant-timeout", "5s"]].concat();
    let ctl = w.daemon("controller-daemon", &co, &ctl_args);
    let mut plant = w.daemon("plant-daemon", &po, &args);
    plant.wait_for_time(1.0, sec(60));
    for (bin, role) in [
        ("plant-daemon", "plant"),
        ("controller-daemon", "controller"),
    ] {
        let out = w.out(&format!("second-{role}"));
        let second = w.daemon(bin, &out, &args);
        let d = second.finish(sec(30));
        assert_eq!(d.code(), Some(1), "second {role}: {}", d.stderr);
        let msg = d.stderr.to_lowercase();
        assert!(
            msg.contains(&format!("another {role} already runs on loop `{}`", w.name)),
            "second {role}: unclear refusal: {}",
            d.stderr
        );
    }
    // The loop runs on; then the plant is killed: the controller's watchdog trips, and the
    // transport answers from the plant's liveliness token, now withdrawn: dead.
    plant.wait_for_time(2.0, sec(60));
    plant.kill9();
    drop(plant);
    let c = ctl.finish(sec(90));
    let cj = controller_summary(&co);
    assert!(
        cj.watchdog.iter().any(|t| t.peer == "dead"),
        "watchdog {:?}\n{}",
        cj.watchdog,
        c.stderr
    );
    assert!(
        fault_of(&cj.faults, FaultKind::PlantLost).is_some(),
        "{:?}",
        cj.faults
    );
}

/// Both ends in this process over a real zenoh TCP link on 127.0.0.1: publish y, wait for it
/// (`block_for_output`), receive it, publish v, wait, receive it, publish telemetry; the loop
/// thread's allocations per round trip are printed (docs/zenoh.md quotes them).
#[test]
fn zenoh_round_trips_allocations_are_measured() {
    let opts = ZenohOptions::new(&format!("zalloc-{}", std::process::id()));
    let before = threads();
    let mut controller = opts.controller().expect("controller");
    let mut plant = opts.plant().expect("plant");
    // The threads zenoh (and the controller's clock pinger) started, by name; the test
    // harness's own threads are in both lists.
    let mut started = threads();
    for t in &before {
        if let Some(i) = started.iter().position(|s| s == t) {
            started.remove(i);
        }
    }
    started.sort();
    println!(
        "zenoh: {} threads started by one plant and one controller session in one process: {started:?}",
        started.len()
    );
    let until = Instant::now() + sec(20);
    while !(plant.controller_connected().unwrap() && controller.peer_present().unwrap()) {
        assert!(Instant::now() < until, "the two ends never met");
        std::thread::sleep(Duration::from_millis(5));
    }
    for k in 0..100 {
        round_trip(&mut plant, &mut controller, k);
    }
    let n = 1_000u64;
    let before = thread_allocations();
    let mut ok = 0u64;
    for k in 100..100 + n {
        ok += u64::from(round_trip(&mut plant, &mut controller, k));
    }
    let allocs = thread_allocations() - before;
    let per = allocs as f64 / n as f64;
    println!(
        "zenoh: {allocs} allocations on the loop thread over {n} round trips (y, v, telemetry): \
         {per:.2} per round trip, {:.2} per sample sent",
        per / 3.0
    );
    assert!(ok >= n * 9 / 10, "only {ok} of {n} round trips came back");
    // Not a rule (the zenoh link is exempted): a ceiling that catches a regression.
    assert!(per < 200.0, "{per} allocations per round trip");
    assert_eq!(plant.mismatched() + controller.mismatched(), 0);
    // The peers' tokens: both alive now; the plant's gone once it closes.
    assert_eq!(
        controller.poll_peer_state().unwrap(),
        Some(PeerState::Alive { pid: None })
    );
    drop(plant);
    let seen = fuzzloop_tests::run::poll_until(sec(10), || {
        matches!(
            controller.poll_peer_state().unwrap(),
            Some(PeerState::Dead { .. })
        )
        .then_some(())
    });
    assert!(seen.is_some(), "the plant's token stayed");
}

/// One round trip of sample `k`: y out, y in, v out, v in, telemetry out; whether both came
/// back intact.
fn round_trip(plant: &mut ZenohPlant, controller: &mut ZenohController, k: u64) -> bool {
    let mut y = PlantOutput {
        run_id: 1,
        n_outputs: 2,
        ..Default::default()
    };
    y.seq = k;
    plant.publish_output(&y).unwrap();
    if wait_output(controller) != Some(y) {
        return false;
    }
    let mut c = Command {
        run_id: 1,
        n_inputs: 2,
        ..Default::default()
    };
    c.seq = k;
    controller.publish_command(&c).unwrap();
    let got = wait_command(plant);
    plant.publish_telemetry(&Telemetry::default()).unwrap();
    got == Some(c)
}

/// The names of this process's threads.
fn threads() -> Vec<String> {
    std::fs::read_dir("/proc/self/task")
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| std::fs::read_to_string(e.path().join("comm")).ok())
                .map(|n| n.trim().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// Polls for a sample, blocking up to 1 s in slices of 100 ms between polls.
fn wait_output(c: &mut ZenohController) -> Option<PlantOutput> {
    for _ in 0..10 {
        if let Some(v) = c.receive_output().unwrap() {
            return Some(v);
        }
        c.block_for_output(Duration::from_millis(100)).unwrap();
    }
    c.receive_output().unwrap()
}

/// Polls for a command, as [`wait_output`].
fn wait_command(p: &mut ZenohPlant) -> Option<Command> {
    for _ in 0..10 {
        if let Some(v) = p.receive_command().unwrap() {
            return Some(v);
        }
        p.block_for_command(Duration::from_millis(100)).unwrap();
    }
    p.receive_command().unwrap()
}
