//! `fuzzloop run` when one of its daemons is killed with `kill -9` (issue 6, item 2, and
//! contract.md's Processes section): the survivor keeps running until the planned end, its safe
//! behaviour is recorded, and `run` writes report.json with every fault and `aborted`, and exits
//! with 3.
//!
//! The runs are of Example 2 (the coupled pendulums), 6 s long, with the kill about 2 s in: its
//! plant stays bounded for seconds in its safe state (v = 0), so the test does not depend on how
//! promptly this machine runs it. (Example 1's plant is open-loop unstable: with v = 0 it leaves
//! every bound about 1.5 s later, a finite escape, and the plant then stops early, as it should.)

use fuzzloop_tests::daemon::{
    CoreLock, Daemon, World, children_of, comm_of, controller_summary, fault, plant_summary, report,
};
use std::path::Path;
use std::time::{Duration, Instant};

/// The watchdog (the config default).
const K: u64 = 10;

fn start_run(w: &World, out: &Path) -> Daemon {
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "2", "--duration", "6s", "--no-plots"])
        .args(["--loop-name", &w.name, "--out"])
        .arg(out);
    Daemon::spawn("fuzzloop run", c)
}

/// The pid of `run`'s child named `comm` (the kernel keeps 15 bytes of it), once it exists.
fn child(run: &mut Daemon, comm: &str) -> u32 {
    let comm = &comm[..comm.len().min(15)];
    let t0 = Instant::now();
    loop {
        if let Some(p) = children_of(run.pid())
            .into_iter()
            .find(|p| comm_of(*p).as_deref() == Some(comm))
        {
            return p;
        }
        assert!(run.running(), "fuzzloop run ended early:\n{}", run.stderr());
        assert!(t0.elapsed() < Duration::from_secs(30), "no {comm} child");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn kill9(pid: u32) {
    // SAFETY: kill(2) on a pid we just found among our child's children, still running.
    let rc = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    assert_eq!(rc, 0, "kill -9 {pid}");
}

#[test]
fn run_keeps_the_plant_running_after_the_controller_is_killed_and_reports_it() {
    let _cores = CoreLock::take();
    let w = World::new("runkc");
    let out = w.out("run");
    let mut run = start_run(&w, &out);
    let ctl = child(&mut run, "controller-daemon");
    let _plant = child(&mut run, "plant-daemon");
    // Tick 0 comes 10 ms after the plant's `accepted`: kill the controller 2 s into the run.
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(2000));
    kill9(ctl);
    let d = run.finish(Duration::from_secs(60));
    assert_eq!(
        d.code(),
        Some(3),
        "exit 3 after a daemon died:\n{}",
        d.stderr
    );
    assert!(
        d.stdout
            .trim_end()
            .ends_with(&format!("wrote {}", out.display())),
        "{}",
        d.stdout
    );
    let report = report(&out);
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("daemon_died: controller-daemon killed by signal 9"),
        "aborted: {}",
        report["aborted"]
    );
    let lost = fault(&report, "controller_lost").unwrap_or_else(|| panic!("{}", report["faults"]));
    assert!(lost["ticks_to_safe"].as_u64().unwrap() <= K + 1, "{lost}");
    assert!(lost["detail"].as_str().unwrap().contains("dead"), "{lost}");
    assert!(
        fault(&report, "daemon_died").is_some(),
        "{}",
        report["faults"]
    );
    // The survivor ran to the planned end, in its safe state.
    let pj = plant_summary(&out);
    assert_eq!(
        pj.ticks, 6000,
        "the plant kept running: {pj:?}\n{}",
        d.stderr
    );
    assert!(pj.aborted.is_none(), "{:?}", pj.aborted);
}

#[test]
fn run_keeps_the_controller_waiting_after_the_plant_is_killed_and_reports_it() {
    let _cores = CoreLock::take();
    let w = World::new("runkp");
    let out = w.out("run");
    let mut run = start_run(&w, &out);
    let _ctl = child(&mut run, "controller-daemon");
    let plant = child(&mut run, "plant-daemon");
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(1500));
    kill9(plant);
    let d = run.finish(Duration::from_secs(90));
    assert_eq!(
        d.code(),
        Some(3),
        "exit 3 after a daemon died:\n{}",
        d.stderr
    );
    let report = report(&out);
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("daemon_died: plant-daemon killed by signal 9"),
        "aborted: {}",
        report["aborted"]
    );
    let lost = fault(&report, "plant_lost").unwrap_or_else(|| panic!("{}", report["faults"]));
    assert!(lost["detail"].as_str().unwrap().contains("dead"), "{lost}");
    assert!(
        fault(&report, "daemon_died").is_some(),
        "{}",
        report["faults"]
    );
    // The controller waited for a new plant until `run` stopped it at the end, and wrote its
    // files.
    let cj = controller_summary(&out);
    assert_eq!(cj.stopped_by.as_deref(), Some("SIGTERM"), "{cj:?}");
}
