//! Loop isolation (issue 6, item 4), with real processes over real iceoryx2 shared memory:
//!
//! - a second controller, or a second plant, started on a loop that has one is refused with a
//!   clear message and exit code 1, and the running loop does not notice;
//! - two loops with different names run at once, in the same iceoryx2 domain (same prefix and
//!   root, so that only the loop name separates them), and their traces are independent: each
//!   lockstep trace equals `fuzzloop sim` of its own config.

use fuzzloop_tests::daemon::{
    CoreLock, Csv, Daemon, FaultKind, World, controller_summary, fault_of, plant_summary,
};
use std::time::Duration;

fn sec(s: u64) -> Duration {
    Duration::from_secs(s)
}

#[test]
fn a_second_controller_or_plant_on_a_loop_is_refused_and_the_loop_runs_on() {
    let _cores = CoreLock::take();
    let w = World::new("second");
    let (po, co) = (w.out("plant"), w.out("ctl"));
    let ctl = w.daemon(
        "controller-daemon",
        &co,
        &["--example", "1", "--duration", "8s"],
    );
    let mut plant = w.daemon("plant-daemon", &po, &["--example", "1", "--duration", "8s"]);
    plant.wait_for_time(1.0, sec(30));
    for (bin, role) in [
        ("controller-daemon", "controller"),
        ("plant-daemon", "plant"),
    ] {
        let out = w.out(&format!("second-{role}"));
        let second = w.daemon(bin, &out, &["--example", "1", "--duration", "8s"]);
        let d = second.finish(sec(20));
        assert_eq!(d.code(), Some(1), "second {role}: {}", d.stderr);
        let msg = d.stderr.to_lowercase();
        assert!(
            msg.contains(&format!("another {role} already runs on loop `{}`", w.name)),
            "second {role}: unclear refusal: {}",
            d.stderr
        );
        assert!(
            msg.contains("--loop-name"),
            "says how to get out: {}",
            d.stderr
        );
        assert!(!msg.contains("panicked"), "{}", d.stderr);
        assert!(
            !out.join(format!("{role}.json")).exists(),
            "a refused {role} runs nothing"
        );
    }
    let p = plant.finish(sec(30));
    let c = ctl.finish(sec(30));
    assert_eq!(
        (p.code(), c.code()),
        (Some(0), Some(0)),
        "{}\n{}",
        p.stderr,
        c.stderr
    );
    let (pj, cj) = (plant_summary(&po), controller_summary(&co));
    assert_eq!(pj.ticks, 8000);
    for faults in [&pj.faults, &cj.faults] {
        assert!(
            fault_of(faults, FaultKind::BadSample).is_none(),
            "{faults:?}"
        );
    }
    // A watchdog trip here can only be a stall of a loaded machine (the peer `alive`): the
    // refused newcomers took nothing away from the loop.
    let peers = pj.watchdog.iter().map(|t| (&t.peer, format!("{t:?}")));
    for (peer, trip) in peers.chain(cj.watchdog.iter().map(|t| (&t.peer, format!("{t:?}")))) {
        assert_eq!(peer, "alive", "{trip}");
    }
    assert_eq!(pj.run_id, cj.run_id);
}

fn lockstep_run(w: &World, example: &str, out: &std::path::Path) -> Daemon {
    let mut c = w.command("fuzzloop");
    c.args([
        "run",
        "--lockstep",
        "--no-plots",
        "--duration",
        "2s",
        "--example",
        example,
    ])
    .args(["--loop-name", &w.name, "--out"])
    .arg(out);
    Daemon::spawn("fuzzloop", c)
}

fn sim(w: &World, example: &str, out: &std::path::Path) {
    let d = Daemon::spawn("fuzzloop", {
        let mut c = w.command("fuzzloop");
        c.args([
            "sim",
            "--no-plots",
            "--duration",
            "2s",
            "--example",
            example,
            "--out",
        ])
        .arg(out);
        c
    })
    .finish(sec(60));
    assert_eq!(d.code(), Some(0), "sim: {}", d.stderr);
}

#[test]
fn two_loops_with_different_names_run_at_once_with_independent_traces() {
    let _cores = CoreLock::take();
    let a = World::new("loops");
    // Same prefix and root: only the loop name keeps them apart.
    let b = a.with_loop_name(&format!("{}-b", a.name));
    let (ra, rb) = (a.out("run-a"), a.out("run-b"));
    // Example 1 on loop a, Example 2 on loop b, at the same time.
    let run_a = lockstep_run(&a, "1", &ra);
    let run_b = lockstep_run(&b, "2", &rb);
    let (da, db) = (run_a.finish(sec(120)), run_b.finish(sec(120)));
    std::mem::forget(b); // shares a's files; a's drop removes them
    assert_eq!(da.code(), Some(0), "loop a: {}", da.stderr);
    assert_eq!(db.code(), Some(0), "loop b: {}", db.stderr);
    for (run, ex) in [(&ra, "1"), (&rb, "2")] {
        let s = a.out(&format!("sim-{ex}"));
        sim(&a, ex, &s);
        let (got, want) = (
            Csv::read(&run.join("trace.csv")),
            Csv::read(&s.join("trace.csv")),
        );
        assert_eq!(got.rows.len(), want.rows.len(), "example {ex}: rows");
        for name in want
            .names
            .iter()
            .filter(|n| n.starts_with('y') || n.starts_with('v') || n.starts_with('x'))
        {
            let (g, w) = (got.col(name), want.col(name));
            let worst = g
                .iter()
                .zip(&w)
                .map(|(g, w)| (g - w).abs())
                .fold(0.0, f64::max);
            assert!(
                worst <= 1e-9,
                "example {ex}, {name}: differs from sim by {worst}"
            );
        }
        let pj = plant_summary(run);
        let cj = controller_summary(run);
        assert_eq!(pj.run_id, cj.run_id, "each controller served its own plant");
        for faults in [&pj.faults, &cj.faults] {
            assert!(
                fault_of(faults, FaultKind::BadSample).is_none(),
                "crosstalk: {faults:?}"
            );
        }
    }
}
