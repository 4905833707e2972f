//! Watchdogs and recovery (issue 6, items 1 and 2), with the real daemons over real iceoryx2
//! shared memory, killed with `kill -9` mid-run:
//!
//! - the controller dies: the plant holds the last command for K ticks, then applies its safe
//!   command (zero), within K + 1 ticks of the last valid command as plant.json and plant.csv
//!   show, and says the controller is dead (iceoryx2's dead-node detection). A controller started
//!   by hand reconnects to the running plant (no new plant run), the plant leaves its safe state,
//!   and tracking recovers;
//! - the plant dies: the controller reports `plant_lost` (dead), freezes its adaptation and
//!   waits; a plant started by hand (a new run id) is picked up, with the observer reset.
//!
//! In both cases the killed daemon's stale shared memory does not block its successor.
//!
//! The controller is killed on Example 2 (the coupled pendulums), whose plant stays bounded for
//! many seconds with v = 0: the test does not depend on how quickly this machine starts the new
//! controller. (Example 1's plant is open-loop unstable and leaves its bound about 1.5 s into
//! the safe state.) The plant is killed on Example 1.

use fuzzloop_tests::daemon::{
    CoreLock, Csv, FaultKind, World, controller_summary, fault_of, plant_summary,
};
use std::time::Duration;

/// The watchdog (the config default).
const K: usize = 10;

/// The one trip of a daemon's `watchdog` list whose peer was found dead (`peer` says what the
/// transport said of it). Other trips may exist on a loaded machine (a peer that stalled for
/// more than K periods: `alive`); they must say so.
fn the_dead_trip<T: std::fmt::Debug>(trips: &[T], peer: impl Fn(&T) -> &str) -> &T {
    let dead: Vec<&T> = trips.iter().filter(|t| peer(t) == "dead").collect();
    assert_eq!(dead.len(), 1, "one dead peer: {trips:?}");
    for t in trips.iter().filter(|t| peer(t) != "dead") {
        assert_eq!(peer(t), "alive", "a stall, not a death: {t:?}");
    }
    dead[0]
}

fn sec(s: u64) -> Duration {
    Duration::from_secs(s)
}

/// Example 2's reference (spec §6): y_1r = 5 sin t + 2 sin(t/2), y_2r = 3 cos 2t + cos t.
fn example2_reference(t: f64) -> [f64; 2] {
    [
        5.0 * t.sin() + 2.0 * (0.5 * t).sin(),
        3.0 * (2.0 * t).cos() + t.cos(),
    ]
}

/// max over rows with t in [t0, t1] of max_i |y_i − y_ir(t)|, for Example 2.
fn tracking_error(csv: &Csv, t0: f64, t1: f64) -> f64 {
    let t = csv.col("t");
    let ys = [csv.col("y1"), csv.col("y2")];
    (0..t.len())
        .filter(|&r| t[r] >= t0 && t[r] <= t1)
        .map(|r| {
            let yr = example2_reference(t[r]);
            (0..2).map(|i| (ys[i][r] - yr[i]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// RMS over rows with t in [t0, t1] of max_i |y_i − y_ir(t)|, for Example 2.
fn tracking_rms(csv: &Csv, t0: f64, t1: f64) -> f64 {
    let t = csv.col("t");
    let ys = [csv.col("y1"), csv.col("y2")];
    let e: Vec<f64> = (0..t.len())
        .filter(|&r| t[r] >= t0 && t[r] <= t1)
        .map(|r| {
            let yr = example2_reference(t[r]);
            (0..2).map(|i| (ys[i][r] - yr[i]).abs()).fold(0.0, f64::max)
        })
        .collect();
    assert!(!e.is_empty(), "no rows in [{t0}, {t1}]");
    (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn a_killed_controller_puts_the_plant_in_its_safe_state_and_a_new_one_resumes_the_loop() {
    let _cores = CoreLock::take();
    let w = World::new("killctl");
    let (po, c1, c2) = (w.out("plant"), w.out("ctl1"), w.out("ctl2"));
    let mut plant = w.daemon("plant-daemon", &po, &["--example", "2", "--duration", "9s"]);
    let mut ctl = w.daemon(
        "controller-daemon",
        &c1,
        &["--example", "2", "--duration", "9s"],
    );
    plant.wait_for_time(2.0, sec(30));
    ctl.kill9();
    drop(ctl);
    plant.wait_for_stderr("controller_lost", sec(5));
    // Let the plant sit in its safe state for a while, then restart the controller by hand.
    std::thread::sleep(Duration::from_millis(500));
    let ctl2 = w.daemon(
        "controller-daemon",
        &c2,
        &["--example", "2", "--duration", "9s"],
    );
    let p = plant.finish(sec(30));
    let c = ctl2.finish(sec(30));
    assert_eq!(p.code(), Some(0), "plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "second controller:\n{}", c.stderr);

    let pj = plant_summary(&po);
    assert_eq!(pj.ticks, 9000, "the plant ran all its ticks");
    // Both controllers are in plant.json, the restarted one too (the killed one wrote no
    // summary: its id is the one the plant first accepted).
    let second = controller_summary(&c2).fields.controller_id;
    let ids = &pj.fields.controller_ids;
    assert!(
        ids.len() == 2 && ids[1] == second,
        "controller_ids {ids:x?}, the restarted controller {second:#x}\n{}",
        p.stderr
    );
    let f = fault_of(&pj.faults, FaultKind::ControllerLost)
        .unwrap_or_else(|| panic!("{:?}", pj.faults));
    let tts = f.ticks_to_safe.expect("ticks_to_safe");
    assert!(tts as usize <= K + 1, "safe after {tts} ticks: {f:?}");
    // However many stalls a loaded machine adds, the death is kept (TripLog::push_keeping).
    let trip = the_dead_trip(&pj.watchdog, |t| &t.peer);
    let detail = &f.detail;
    assert!(detail.contains("dead"), "dead-node detection: {detail}");
    assert!(
        detail.contains("recovered"),
        "the plant left its safe state: {detail}"
    );
    assert!(trip.recovered_tick.is_some(), "{trip:?}");
    assert_eq!(trip.ticks_to_safe, tts, "{trip:?}");

    // plant.csv: the last applied command before the gap, the held ones, then v = 0 exactly.
    let csv = Csv::read(&po.join("plant.csv"));
    // Held: a late command, or an overrun (skipped) tick, which has no command either.
    let skipped = csv.col("skipped");
    let late: Vec<f64> = csv
        .col("late")
        .iter()
        .zip(&skipped)
        .map(|(l, s)| l + s)
        .collect();
    let (v1, v2) = (csv.col("v1"), csv.col("v2"));
    let trip_tick = trip.tick as usize;
    let last_ok = trip
        .last_valid_tick
        .expect("a valid command before the trip") as usize;
    assert_eq!(late[last_ok], 0.0, "tick {last_ok} applied a command");
    assert!(
        (last_ok + 1..trip_tick).all(|k| late[k] != 0.0),
        "no valid command in between"
    );
    let safe = (last_ok + 1..late.len())
        .find(|&k| v1[k] == 0.0 && v2[k] == 0.0)
        .expect("a safe command");
    assert_eq!(
        safe, trip_tick,
        "the trace shows the safe command from the trip's tick"
    );
    assert!(
        safe - last_ok <= K + 1,
        "safe at tick {safe}, last valid {last_ok}"
    );
    assert_eq!(safe - last_ok, tts as usize, "report and trace agree");
    for k in last_ok + 1..safe {
        assert_eq!(
            (v1[k], v2[k]),
            (v1[last_ok], v2[last_ok]),
            "tick {k} holds the last command"
        );
    }
    // The safe state lasts until the second controller answers, then commands apply again.
    let back = (safe..late.len())
        .find(|&k| late[k] == 0.0)
        .expect("the loop resumed");
    assert!(
        (safe..back).all(|k| v1[k] == 0.0 && v2[k] == 0.0),
        "v = 0 while safe"
    );
    assert!(back - safe > 400, "safe for {} ticks only", back - safe);
    let resumed = late[back..].iter().filter(|l| **l == 0.0).count();
    // Most ticks after it were answered (nearly all on a quiet machine; late ones are timing).
    assert!(
        resumed > (late.len() - back) / 2,
        "answered after the restart: {resumed}"
    );
    // Tracking recovers: over the run's last 2 s the RMS error is as small as in a normal run
    // (RMS, not the largest error, which one stall of a loaded machine sets: 0.17–0.27 seen).
    let t_end = 9.0;
    let err = tracking_rms(&csv, t_end - 2.0, t_end);
    assert!(
        err < 0.15,
        "tracking RMS error {err} over the last 2 s after the restart"
    );
    // ... from an error the safe state made large (v = 0 while the reference moves on).
    let t_of = |k: usize| csv.col("t")[k];
    let err_safe = tracking_error(&csv, t_of(safe), t_of(back));
    assert!(
        err_safe > 10.0 * err,
        "the safe state left the reference ({err_safe}), tracking came back ({err})"
    );
    assert!(csv.non_finite().is_empty());
    // The second controller joined the same plant run.
    let cj = controller_summary(&c2);
    assert_eq!(cj.run_id, pj.run_id);
}

#[test]
fn a_killed_plant_is_reported_lost_and_a_new_plant_is_picked_up() {
    let _cores = CoreLock::take();
    let w = World::new("killplant");
    let (co, p1, p2) = (w.out("ctl"), w.out("plant1"), w.out("plant2"));
    let mut ctl = w.daemon(
        "controller-daemon",
        &co,
        &["--example", "1", "--duration", "8s"],
    );
    let mut plant = w.daemon("plant-daemon", &p1, &["--example", "1", "--duration", "8s"]);
    plant.wait_for_time(2.0, sec(30));
    plant.kill9();
    drop(plant);
    ctl.wait_for_stderr("plant_lost", sec(5));
    std::thread::sleep(Duration::from_millis(500));
    let plant2 = w.daemon("plant-daemon", &p2, &["--example", "1", "--duration", "3s"]);
    let p = plant2.finish(sec(30));
    let c = ctl.finish(sec(30));
    assert_eq!(p.code(), Some(0), "second plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "controller:\n{}", c.stderr);

    let cj = controller_summary(&co);
    let f = fault_of(&cj.faults, FaultKind::PlantLost).unwrap_or_else(|| panic!("{:?}", cj.faults));
    let trip = the_dead_trip(&cj.watchdog, |t| &t.peer);
    let detail = &f.detail;
    assert!(detail.contains("dead"), "dead-node detection: {detail}");
    assert!(detail.contains("froze"), "adaptation frozen: {detail}");
    assert!(
        trip.resumed_seq.is_some(),
        "the new plant was answered: {trip:?}"
    );
    // It accepted two plant runs, the second one the new plant's.
    let pj = plant_summary(&p2);
    let runs = &cj.fields.run_ids;
    assert_eq!(runs.len(), 2, "{runs:?}");
    assert_eq!(runs[1], pj.run_id);
    assert_eq!(trip.picked_up_run_id, Some(pj.run_id), "{trip:?}");
    assert_eq!(cj.run_id, pj.run_id, "the summary's run is the last one");
    // The new plant ran normally.
    assert_eq!(pj.ticks, 3000);
    // The controller answered it throughout: a watchdog trip of the new plant can only be one
    // of this VM's multi-millisecond stalls (the controller alive), each recovered from; never
    // a controller taken for dead or gone.
    for t in &pj.watchdog {
        assert_eq!(
            t.peer, "alive",
            "a stall, not a lost controller: {t:?}\ncontroller:\n{}",
            c.stderr
        );
        assert!(t.recovered_tick.is_some(), "recovered: {t:?}");
    }
    // Most of its commands were applied (on a quiet machine nearly all; a loaded one makes
    // some late, which is timing, not behaviour).
    assert!(pj.late_commands < pj.ticks / 2, "{}", pj.late_commands);
    // The observer was reset for the new plant: x̂ at its first sample is x̂(0) = 0.
    let csv = Csv::read(&co.join("controller.csv"));
    let seq = csv.col("seq");
    let restart = (1..seq.len())
        .find(|&r| seq[r] < seq[r - 1])
        .expect("controller.csv shows the second run");
    for x in ["xh11", "xh12", "xh21", "xh22"] {
        assert_eq!(
            csv.col(x)[restart],
            0.0,
            "{x} at the new plant's first sample"
        );
        assert_ne!(csv.col(x)[restart - 1], 0.0, "{x} before the reset");
    }
    assert!(csv.non_finite().is_empty());
}
