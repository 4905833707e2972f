//! Fault injection (issue 6, item 3): a test publisher sends each kind of bad sample to a real
//! daemon over real iceoryx2 shared memory, and every one is rejected, counted under its reason,
//! aggregated into one `bad_sample` fault, and never applied. No NaN and no injected value reaches
//! any trace.
//!
//! - bad commands into a `plant-daemon` in lockstep, whose controller is the injector
//!   ([`FakeController`], answering with a real controller). Lockstep makes the plant wait for
//!   every command however slow the (unpinned, possibly preempted) test thread is, so every bad
//!   command meets the plant at a known tick; the rules are the same as in real time;
//! - bad plant outputs into a real-time `controller-daemon`, whose plant is the injector
//!   ([`FakePlant`], a real `PlantSim` on the injector's clock, waiting for each answer so that
//!   a preempted test thread cannot make the loop diverge). The controller's watchdog is set to
//!   1000 periods there: this test is about samples, not silences;
//! - a plant that stalls for 4 K periods and comes back: the controller reports `plant_lost`
//!   (alive, only slow), freezes its adaptation for K samples, and resumes. Its period is 10 ms,
//!   so that only the deliberate stall trips the 100 ms watchdog;
//! - a plant that leaves cleanly without a LAST sample: the controller finds its publisher gone
//!   and stops (`plant_gone`, exit 3) instead of waiting for a successor;
//! - a real-time `plant-daemon` whose (fake) controller falls silent for more than K ticks: its
//!   samples say what it applied (protocol v2): new while answered, then held, then safe from
//!   the K-th silent tick on, all with `episode_start` = the first silent tick, then new again.

use fuzzloop_protocol::controller_to_plant::COMMAND_FLAG_FROZEN;
use fuzzloop_protocol::plant_to_controller::OUTPUT_FLAG_LAST;
use fuzzloop_protocol::{AppliedKind, Command, PlantOutput};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_tests::daemon::{
    AbortReason, CoreLock, Csv, Fault, FaultKind, World, controller_summary, fault_of,
    plant_summary,
};
use fuzzloop_tests::example;
use fuzzloop_tests::inject::{
    BadCommand, BadOutput, FakeController, FakePlant, MARKER, example1_fake_plant,
};
use fuzzloop_tools::sim::build_loop;
use std::collections::BTreeMap;
use std::time::Duration;

const PERIOD: &str = "2ms";
const PERIOD_NS: u64 = 2_000_000;
const PERIOD_S: f64 = 0.002;
/// How long the injector waits for the daemon's answer to a good sample.
const ANSWER_WAIT_NS: u64 = 2_000_000_000;
/// The plant's and the controller's watchdog (the config default).
const K: u64 = 10;

/// The `bad_sample` fault must sum the rejections and name every reason with its count.
fn check_bad_sample_fault(faults: &[Fault], rejected: &BTreeMap<String, u64>) {
    let total: u64 = rejected.values().sum();
    let f = fault_of(faults, FaultKind::BadSample)
        .unwrap_or_else(|| panic!("no bad_sample fault: {faults:?}"));
    assert_eq!(f.count, total, "{f:?}");
    for (reason, n) in rejected.iter().filter(|(_, n)| **n > 0) {
        assert!(
            f.detail.contains(&format!("{reason} {n}")),
            "detail `{}` lacks `{reason} {n}`",
            f.detail
        );
    }
    let kinds: Vec<FaultKind> = faults.iter().map(|f| f.kind).collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == FaultKind::BadSample).count(),
        1,
        "one entry per kind: {kinds:?}"
    );
}

#[test]
fn every_kind_of_bad_command_is_rejected_counted_and_never_applied() {
    let _cores = CoreLock::take();
    let w = World::new("badcmd");
    let out = w.out("plant");
    let plant = w.daemon(
        "plant-daemon",
        &out,
        &[
            "--example",
            "1",
            "--period",
            PERIOD,
            "--duration",
            "3s",
            "--lockstep",
        ],
    );
    let mut fc = FakeController::connect(&w.options(), 2, PERIOD_NS, Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("injector: {e}\nplant stderr:\n{}", plant.stderr()));
    let mut lp = build_loop(&example(1).file, PERIOD_S).unwrap();
    // Three rounds of every kind, one kind every 7 ticks from tick 100.
    let schedule = |k: u64| -> Option<BadCommand> {
        let n = BadCommand::ALL.len() as u64;
        (k >= 100 && (k - 100).is_multiple_of(7) && (k - 100) / 7 < 3 * n)
            .then(|| BadCommand::ALL[((k - 100) / 7 % n) as usize])
    };
    let mut injected: Vec<(u64, BadCommand)> = Vec::new();
    let mut v = [0.0; 2];
    loop {
        let y = fc
            .next_output(Duration::from_secs(5))
            .unwrap()
            .unwrap_or_else(|| panic!("no output from the plant\n{}", plant.stderr()));
        lp.controller.step(y.t_plant_s, &y.y[..2], &mut v).unwrap();
        let good = fc.answer(&y, &v);
        let bad = schedule(y.seq);
        if let Some(b) = bad.filter(|b| !b.after_good()) {
            fc.send(&b.make(&good)).unwrap();
        }
        fc.send(&good).unwrap();
        if let Some(b) = bad.filter(|b| b.after_good()) {
            fc.send(&b.make(&good)).unwrap();
        }
        if let Some(b) = bad {
            injected.push((y.seq, b));
        }
        if y.flags & OUTPUT_FLAG_LAST != 0 {
            break;
        }
    }
    let done = plant.finish(Duration::from_secs(20));
    assert_eq!(done.code(), Some(0), "plant stderr:\n{}", done.stderr);
    let pj = plant_summary(&out);
    let csv = Csv::read(&out.join("plant.csv"));
    let late = csv.col("late");
    // Lockstep: every good command was applied at its tick.
    assert!(
        late.iter().all(|l| *l == 0.0),
        "a good command was not applied"
    );
    let mut want: BTreeMap<String, u64> = BTreeMap::new();
    let mut stale = 0;
    for (_, b) in &injected {
        match b.reason() {
            Some(r) => *want.entry(r.to_string()).or_default() += 1,
            None => stale += 1,
        }
    }
    let rejected = pj.rejected.clone();
    for (reason, n) in &want {
        assert_eq!(
            rejected.get(reason).copied().unwrap_or(0),
            *n,
            "reason {reason}: rejected {rejected:?}, injected {want:?}"
        );
    }
    assert_eq!(
        rejected.values().sum::<u64>(),
        want.values().sum::<u64>(),
        "nothing else rejected: {rejected:?}"
    );
    assert_eq!(
        pj.fields.stale_commands, stale,
        "late answers are stale, not rejected"
    );
    check_bad_sample_fault(&pj.faults, &rejected);
    // Never applied: no NaN anywhere in plant.csv, and the injected value never in v.
    assert_eq!(csv.non_finite(), vec![], "non-finite cells in plant.csv");
    for j in ["v1", "v2"] {
        assert!(
            !csv.col(j).contains(&MARKER),
            "an injected command reached the plant ({j})"
        );
    }
    // Lockstep: the watchdog is off.
    assert!(
        fault_of(&pj.faults, FaultKind::ControllerLost).is_none(),
        "{:?}",
        pj.faults
    );
}

#[test]
fn every_kind_of_bad_output_is_rejected_counted_and_never_reaches_the_controller() {
    let _cores = CoreLock::take();
    let w = World::new("badout");
    let out = w.out("controller");
    let config = w.out("watchdog-1000.toml");
    let text = fuzzloop_tools::builtin::example(1).unwrap().1.replace(
        "[loop]                # parsed by fuzzloop-rt; defaults otherwise",
        "[loop]\nwatchdog_ticks = 1000",
    );
    assert!(text.contains("watchdog_ticks = 1000"));
    std::fs::write(&config, text).unwrap();
    let ctl = w.daemon(
        "controller-daemon",
        &out,
        &[
            "--config",
            config.to_str().unwrap(),
            "--period",
            PERIOD,
            "--duration",
            "3s",
            "--wait",
            "spin",
        ],
    );
    let run_id = 0x1234_5678_9abc_def0;
    let (mut fp, mut plant) = example1_fake_plant(
        &w.options(),
        run_id,
        PERIOD_NS,
        K as u32,
        false,
        Duration::from_secs(20),
    )
    .unwrap_or_else(|e| panic!("injector: {e}\ncontroller stderr:\n{}", ctl.stderr()));
    let ticks = 1500u64;
    let schedule = |k: u64| -> Option<BadOutput> {
        let n = BadOutput::ALL.len() as u64;
        (k >= 100 && (k - 100).is_multiple_of(7) && (k - 100) / 7 < 3 * n)
            .then(|| BadOutput::ALL[((k - 100) / 7 % n) as usize])
    };
    let mut want: BTreeMap<String, u64> = BTreeMap::new();
    let mut prev: Vec<PlantOutput> = Vec::new();
    let mut seen: Vec<Command> = Vec::new();
    let (mut y, mut v, mut u) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    let mut answered = 0;
    for k in 0..ticks {
        FakePlant::sleep_until(fp.deadline_ns(k));
        plant.output(&mut y);
        let good = fp.output(k, &y, k + 1 == ticks);
        if let Some(b) = schedule(k) {
            fp.publish(&b.make(&good, &prev)).unwrap();
            *want.entry(b.reason().to_string()).or_default() += 1;
        }
        fp.publish(&good).unwrap();
        prev.push(good);
        let until = monotonic_ns() + ANSWER_WAIT_NS;
        if let Some(c) = fp.command_for(k, until, &mut seen).unwrap() {
            v.copy_from_slice(&c.v[..2]);
            answered += 1;
        }
        plant.advance(k as f64 * PERIOD_S, PERIOD_S, &v, &mut u);
    }
    let done = ctl.finish(Duration::from_secs(20));
    assert_eq!(done.code(), Some(0), "controller stderr:\n{}", done.stderr);
    assert_eq!(answered, ticks, "every good sample answered");
    let cj = controller_summary(&out);
    let rejected = cj.rejected.clone();
    assert_eq!(
        rejected
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(k, n)| (k.clone(), *n))
            .collect::<BTreeMap<_, _>>(),
        want,
        "rejected by reason"
    );
    check_bad_sample_fault(&cj.faults, &rejected);
    // No bad sample reached the controller: every command is finite and answers a good sample.
    for c in &seen {
        assert!(c.inputs().iter().all(|v| v.is_finite()), "{c:?}");
        assert_eq!(c.run_id, run_id, "{c:?}");
        assert!(
            c.seq < ticks,
            "a command answers an injected future sample: {c:?}"
        );
    }
    let csv = Csv::read(&out.join("controller.csv"));
    assert_eq!(
        csv.non_finite(),
        vec![],
        "non-finite cells in controller.csv"
    );
    for col in ["y1", "y2"] {
        assert!(
            !csv.col(col).contains(&MARKER),
            "an injected {col} reached the controller"
        );
    }
    assert!(
        fault_of(&cj.faults, FaultKind::PlantLost).is_none(),
        "{:?}",
        cj.faults
    );
}

#[test]
fn a_stalled_plant_is_reported_alive_adaptation_freezes_and_the_loop_resumes() {
    let _cores = CoreLock::take();
    let w = World::new("stall");
    let out = w.out("controller");
    let ctl = w.daemon(
        "controller-daemon",
        &out,
        &[
            "--example",
            "1",
            "--period",
            "10ms",
            "--duration",
            "3s",
            "--wait",
            "spin",
        ],
    );
    let (period_ns, period_s) = (10_000_000, 0.01);
    let run_id = 0x0bad_cafe;
    let (mut fp, mut plant) = example1_fake_plant(
        &w.options(),
        run_id,
        period_ns,
        K as u32,
        false,
        Duration::from_secs(20),
    )
    .unwrap_or_else(|e| panic!("injector: {e}\ncontroller stderr:\n{}", ctl.stderr()));
    let ticks = 300u64;
    // Ticks 100..140 are never published: 40 periods of silence, 4 K.
    let stalled = 100..140u64;
    let mut seen: Vec<Command> = Vec::new();
    let (mut y, mut v, mut u) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    let mut answers: BTreeMap<u64, Command> = BTreeMap::new();
    for k in 0..ticks {
        FakePlant::sleep_until(fp.deadline_ns(k));
        plant.output(&mut y);
        if !stalled.contains(&k) {
            fp.publish(&fp.output(k, &y, k + 1 == ticks)).unwrap();
            let until = monotonic_ns() + ANSWER_WAIT_NS;
            if let Some(c) = fp.command_for(k, until, &mut seen).unwrap() {
                v.copy_from_slice(&c.v[..2]);
                answers.insert(k, c);
            }
        }
        plant.advance(k as f64 * period_s, period_s, &v, &mut u);
    }
    let done = ctl.finish(Duration::from_secs(20));
    assert_eq!(done.code(), Some(0), "controller stderr:\n{}", done.stderr);
    let cj = controller_summary(&out);
    let f = fault_of(&cj.faults, FaultKind::PlantLost)
        .unwrap_or_else(|| panic!("no plant_lost: {:?}", cj.faults));
    assert_eq!(f.count, 1, "{f:?}");
    let detail = &f.detail;
    assert!(
        detail.contains("alive"),
        "the plant was only slow: {detail}"
    );
    // The watchdog tripped K periods after the last sample before the stall (99).
    let first = f.first_tick;
    assert!(
        (99 + K..=99 + K + 1).contains(&first),
        "first_tick {first}: {f:?}"
    );
    // Before the stall, nothing frozen; after it, the first K answers carry the frozen flag, then
    // adaptation resumes.
    let frozen = |k: u64| answers.get(&k).map(|c| c.flags & COMMAND_FLAG_FROZEN != 0);
    assert!(
        (0..100).all(|k| frozen(k) == Some(false)),
        "frozen before the stall"
    );
    let after: Vec<u64> = answers.keys().copied().filter(|k| *k >= 140).collect();
    assert_eq!(
        after.len(),
        160,
        "the loop resumed: every sample after the stall answered"
    );
    for k in after.iter().take(K as usize) {
        assert_eq!(
            frozen(*k),
            Some(true),
            "answer {k} right after the stall is not frozen"
        );
    }
    for k in after.iter().skip(K as usize) {
        assert_eq!(
            frozen(*k),
            Some(false),
            "answer {k}: adaptation did not resume"
        );
    }
}

/// The slow loop of the tests below: 10 ms, so that the injector keeps time on a loaded machine.
const SLOW_PERIOD_NS: u64 = 10_000_000;
const SLOW_PERIOD_S: f64 = 0.01;

/// A real controller-daemon (Example 1 at 10 ms, 3 s, spinning) writing into `out`, the fake plant
/// of run `run_id` connected to it, and the simulated plant the fake one publishes.
fn controller_and_fake_plant(
    w: &World,
    out: &std::path::Path,
    run_id: u64,
) -> (
    fuzzloop_tests::daemon::Daemon,
    FakePlant,
    fuzzloop_models::PlantSim,
) {
    let ctl = w.daemon(
        "controller-daemon",
        out,
        &[
            "--example",
            "1",
            "--period",
            "10ms",
            "--duration",
            "3s",
            "--wait",
            "spin",
        ],
    );
    let (fp, plant) = example1_fake_plant(
        &w.options(),
        run_id,
        SLOW_PERIOD_NS,
        K as u32,
        false,
        Duration::from_secs(20),
    )
    .unwrap_or_else(|e| {
        panic!(
            "injector: {e}
controller stderr:
{}",
            ctl.stderr()
        )
    });
    (ctl, fp, plant)
}

/// How a plant leaves cleanly (its ports dropped) without a LAST sample.
#[derive(Debug, Clone, Copy)]
enum Leave {
    /// Right after its last sample: the watchdog trips, and iceoryx2 answers `gone`.
    AtOnce,
    /// It stalls past the trip (iceoryx2 answers `alive`), then leaves.
    AfterStalling,
    /// After the handshake, before its first sample: no trip at all.
    BeforeTheFirstSample,
}

#[test]
fn a_plant_that_leaves_without_a_last_sample_stops_the_controller() {
    let _cores = CoreLock::take();
    for (i, leave) in [
        Leave::AtOnce,
        Leave::AfterStalling,
        Leave::BeforeTheFirstSample,
    ]
    .into_iter()
    .enumerate()
    {
        let w = World::new(&format!("leave{i}"));
        let out = w.out("controller");
        let (ctl, mut fp, mut plant) = controller_and_fake_plant(&w, &out, 0x1ea7e + i as u64);
        let period_s = SLOW_PERIOD_S;
        let mut seen = Vec::new();
        let (mut y, mut v, mut u) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        let ticks = if matches!(leave, Leave::BeforeTheFirstSample) {
            0
        } else {
            50
        };
        for k in 0..ticks {
            FakePlant::sleep_until(fp.deadline_ns(k));
            plant.output(&mut y);
            fp.publish(&fp.output(k, &y, false)).unwrap();
            if let Some(c) = fp
                .command_for(k, monotonic_ns() + ANSWER_WAIT_NS, &mut seen)
                .unwrap()
            {
                v.copy_from_slice(&c.v[..2]);
            }
            plant.advance(k as f64 * period_s, period_s, &v, &mut u);
        }
        if matches!(leave, Leave::AfterStalling) {
            // 5 K periods: the watchdog trips after K, and iceoryx2 answers that it is alive.
            std::thread::sleep(Duration::from_nanos(5 * K * SLOW_PERIOD_NS));
        }
        // A clean exit without a LAST sample: the ports go, nothing is left to wait for. The
        // controller's --plant-timeout is 30 s: it must not wait for it.
        drop(fp);
        let t_left = std::time::Instant::now();
        let done = ctl.finish(Duration::from_secs(20));
        eprintln!(
            "{leave:?}: stopped {:?} after the plant left",
            t_left.elapsed()
        );
        assert_eq!(
            done.code(),
            Some(3),
            "{leave:?}: controller stderr:\n{}",
            done.stderr
        );
        let cj = controller_summary(&out);
        let reason = cj.aborted.as_ref().map(|a| &a.reason);
        assert!(
            matches!(reason, Some(AbortReason::PlantGone(d)) if d.contains("left the loop without a LAST sample")),
            "{leave:?}: {reason:?}\n{}",
            done.stderr
        );
        assert_eq!(cj.ticks, ticks, "{leave:?}");
        match leave {
            Leave::AtOnce => {
                let f = fault_of(&cj.faults, FaultKind::PlantLost)
                    .unwrap_or_else(|| panic!("{:?}", cj.faults));
                assert!(f.detail.contains("gone"), "{f:?}");
            }
            Leave::AfterStalling => {
                let f = fault_of(&cj.faults, FaultKind::PlantLost)
                    .unwrap_or_else(|| panic!("{:?}", cj.faults));
                assert!(f.detail.contains("alive"), "{f:?}");
            }
            Leave::BeforeTheFirstSample => {
                assert!(
                    fault_of(&cj.faults, FaultKind::PlantLost).is_none(),
                    "{:?}",
                    cj.faults
                );
            }
        }
    }
}

/// A plant whose samples keep arriving but are all rejected (NaN outputs) is not "only slow": the
/// controller's watchdog says the samples arrived and were rejected.
#[test]
fn a_plant_sending_only_rejected_samples_is_reported_as_such_not_as_slow() {
    let _cores = CoreLock::take();
    let w = World::new("nansent");
    let out = w.out("controller");
    let (ctl, mut fp, mut plant) = controller_and_fake_plant(&w, &out, 0x0ba5_e11a);
    let (period_ns, period_s) = (SLOW_PERIOD_NS, SLOW_PERIOD_S);
    let mut seen = Vec::new();
    let (mut y, mut v, mut u) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    let ticks = 100u64;
    for k in 0..ticks {
        FakePlant::sleep_until(fp.deadline_ns(k));
        plant.output(&mut y);
        let mut s = fp.output(k, &y, k + 1 == ticks);
        // From tick 30 to 59, every sample is NaN: they arrive, and are rejected.
        if (30..60).contains(&k) {
            s.y[0] = f64::NAN;
        }
        fp.publish(&s).unwrap();
        let wait = if (30..60).contains(&k) {
            monotonic_ns() + period_ns / 2
        } else {
            monotonic_ns() + ANSWER_WAIT_NS
        };
        if let Some(c) = fp.command_for(k, wait, &mut seen).unwrap() {
            v.copy_from_slice(&c.v[..2]);
        }
        plant.advance(k as f64 * period_s, period_s, &v, &mut u);
    }
    let done = ctl.finish(Duration::from_secs(20));
    assert_eq!(done.code(), Some(0), "controller stderr:\n{}", done.stderr);
    let cj = controller_summary(&out);
    assert_eq!(
        cj.rejected.get("non_finite"),
        Some(&30),
        "{:?}",
        cj.rejected
    );
    let f = fault_of(&cj.faults, FaultKind::PlantLost)
        .unwrap_or_else(|| panic!("no plant_lost: {:?}", cj.faults));
    assert!(
        f.detail.contains("arrived and were rejected") && !f.detail.contains("only slow"),
        "{f:?}"
    );
    assert!(
        done.stderr
            .contains("arrived since the last valid one and were rejected"),
        "{}",
        done.stderr
    );
}

#[test]
fn a_plant_reports_new_then_held_then_safe_after_a_silent_controller() {
    let _cores = CoreLock::take();
    let w = World::new("applied");
    let out = w.out("plant");
    let plant = w.daemon(
        "plant-daemon",
        &out,
        &["--example", "1", "--period", PERIOD, "--duration", "1.2s"],
    );
    let mut fc = FakeController::connect(&w.options(), 2, PERIOD_NS, Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("fake controller: {e}\nplant stderr:\n{}", plant.stderr()));
    let mut lp = build_loop(&example(1).file, PERIOD_S).unwrap();
    // Silent for the ticks 300..300 + SILENT (more than K): no command answers them.
    const J0: u64 = 300;
    const SILENT: u64 = K + 6;
    let mut sent: BTreeMap<u64, [f64; 2]> = BTreeMap::new();
    let mut seen: Vec<PlantOutput> = Vec::new();
    let mut v = [0.0; 2];
    loop {
        let y = fc
            .next_output(Duration::from_secs(5))
            .unwrap()
            .unwrap_or_else(|| panic!("no output from the plant\n{}", plant.stderr()));
        lp.controller.step(y.t_plant_s, &y.y[..2], &mut v).unwrap();
        if !(J0..J0 + SILENT).contains(&y.seq) {
            fc.send(&fc.answer(&y, &v)).unwrap();
            sent.insert(y.seq, v);
        }
        seen.push(y);
        if y.flags & OUTPUT_FLAG_LAST != 0 {
            break;
        }
    }
    let done = plant.finish(Duration::from_secs(20));
    assert_eq!(done.code(), Some(0), "plant stderr:\n{}", done.stderr);

    let kinds = |from: u64, to: u64| -> Vec<(u64, &'static str, Option<u64>, Option<u64>)> {
        seen.iter()
            .filter(|y| (from..to).contains(&y.seq))
            .map(|y| {
                let a = y.applied().expect("a known kind");
                (y.seq, a.kind.label(), a.seq, a.episode_start)
            })
            .collect()
    };
    // Sample 0 (unless a loaded machine made the plant skip it) reports nothing applied.
    if let Some(first) = seen.iter().find(|y| y.seq == 0) {
        let a = first.applied().unwrap();
        assert_eq!(
            (a.kind, a.seq, a.episode_start),
            (AppliedKind::None, None, None)
        );
    }
    for y in &seen {
        assert_eq!(y.n_inputs, 2);
        let a = y.applied().unwrap();
        if a.kind == AppliedKind::New {
            // A new command is the one answering the sample before, as sent.
            let k = y.seq - 1;
            assert_eq!(a.seq, Some(k), "{a:?}");
            assert_eq!(Some(&[a.v[0], a.v[1]]), sent.get(&k), "sample {}", y.seq);
            assert_eq!(a.episode_start, None);
        }
    }
    // The silence: every sample that describes one of its ticks (samples J0 + 1 ..= J0 +
    // SILENT) is held until the K-th silent tick, safe from it on, all in one episode that
    // began at the first silent tick (earlier only if the test thread itself was late just
    // before, under load).
    let window: Vec<&PlantOutput> = seen
        .iter()
        .filter(|y| (J0 + 1..=J0 + SILENT).contains(&y.seq))
        .collect();
    // (A loaded machine may make the plant skip some ticks: their samples are missing.)
    assert!(window.len() >= 2, "{:?}", kinds(J0, J0 + SILENT + 2));
    let e = window[0]
        .applied()
        .unwrap()
        .episode_start
        .expect("an episode");
    assert!(
        e <= J0,
        "episode from {e}: {:?}",
        kinds(J0, J0 + SILENT + 2)
    );
    for y in &window {
        let a = y.applied().unwrap();
        let tick = y.seq - 1;
        assert_eq!(a.episode_start, Some(e), "sample {}", y.seq);
        if tick < e + K - 1 {
            assert_eq!(
                a.kind,
                AppliedKind::Held,
                "{:?}",
                kinds(J0, J0 + SILENT + 2)
            );
            assert_eq!(
                a.seq,
                Some(e - 1),
                "the held command is the last one applied"
            );
            assert_eq!(Some(&[a.v[0], a.v[1]]), sent.get(&(e - 1)));
        } else {
            assert_eq!(
                a.kind,
                AppliedKind::Safe,
                "{:?}",
                kinds(J0, J0 + SILENT + 2)
            );
            assert_eq!(a.seq, None);
            assert_eq!(&a.v[..2], &[0.0, 0.0], "the safe command is zero");
        }
    }
    assert!(
        window
            .iter()
            .any(|y| y.applied().unwrap().kind == AppliedKind::Safe),
        "{:?}",
        kinds(J0, J0 + SILENT + 2)
    );
    // Answered again: the plant applies the commands as new.
    assert!(
        seen.iter()
            .filter(|y| y.seq > J0 + SILENT + 1)
            .any(|y| y.applied().unwrap().kind == AppliedKind::New),
        "{:?}",
        kinds(J0 + SILENT, J0 + SILENT + 20)
    );
}
