//! `fuzzloop run` when one of its daemons is killed with `kill -9` (issue 6, item 2, and
//! contract.md's Processes section): the survivor keeps running until the planned end, its safe
//! behaviour is recorded, and `run` writes report.json with every fault and `aborted`, and exits
//! with 3.
//!
//! Then the flight record: a controller SIGKILLed 3 s into a 6 s run, both daemons killed,
//! daemons run by hand with one killed and merged by `fuzzloop merge DIR`: the rows, latency
//! samples and faults recorded up to the kill are in trace.csv and report.json, and no record,
//! reservation or temporary file is left. The loop threads take no page fault after tick 0. A
//! 1 MiB tmpfs as `--out` is refused before tick 0 with exit 1, naming the path and the bytes,
//! and nothing is left in it (skipped where a tmpfs cannot be mounted).
//!
//! The runs are of Example 2 (the coupled pendulums), 6 s long, with the kill about 2 s in: its
//! plant stays bounded for seconds in its safe state (v = 0), so the test does not depend on how
//! promptly this machine runs it. (Example 1's plant is open-loop unstable: with v = 0 it leaves
//! every bound about 1.5 s later, a finite escape, and the plant then stops early, as it should.)

use fuzzloop_tests::daemon::{
    CoreLock, Csv, Daemon, World, children_of, comm_of, controller_summary, fault, plant_summary,
    report,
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

/// A plant stuck in a tick (here: stopped with SIGSTOP, so that SIGTERM cannot reach it either)
/// holds the run past its planned end: `run` stops both, and the reason names the plant, the one
/// that was stuck, not the controller that was waiting for it.
#[test]
fn a_stuck_plant_is_the_one_the_timeout_names() {
    let _cores = CoreLock::take();
    let w = World::new("runstuck");
    let out = w.out("run");
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "2", "--duration", "2s", "--no-plots"])
        .args(["--loop-name", &w.name, "--out"])
        .arg(&out);
    let mut run = Daemon::spawn("fuzzloop run", c);
    let _ctl = child(&mut run, "controller-daemon");
    let plant = child(&mut run, "plant-daemon");
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on a pid we just found among our child's children, still running.
    let rc = unsafe { libc::kill(plant as libc::pid_t, libc::SIGSTOP) };
    assert_eq!(rc, 0, "kill -STOP {plant}");
    let d = run.finish(Duration::from_secs(60));
    assert_eq!(d.code(), Some(3), "{}", d.stderr);
    let report = report(&out);
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("timed_out: plant-daemon still running")
            && reason.contains("did not stop after SIGTERM"),
        "aborted: {}\n{}",
        report["aborted"],
        d.stderr
    );
    let lost = fault(&report, "plant_lost").unwrap_or_else(|| panic!("{}", report["faults"]));
    assert!(lost["detail"].as_str().unwrap().contains("alive"), "{lost}");
}

// The flight record (issue "A flight recorder that survives the process"): what a daemon
// recorded up to a SIGKILL is in its record, and the merge (`run`'s, or `fuzzloop merge DIR`)
// puts it in trace.csv and report.json, then removes the record.

/// plant.csv's rows whose command was applied (late = 0 and skipped = 0) before `t_kill`:
/// each is a sample the controller answered, so the controller recorded at least that many rows.
fn applied_before(out: &Path, t_kill: f64) -> usize {
    let plant = Csv::read(&out.join("plant.csv"));
    let (late, skipped) = (plant.col("late"), plant.col("skipped"));
    plant
        .col("t")
        .iter()
        .enumerate()
        .filter(|(k, t)| **t < t_kill && late[*k] == 0.0 && skipped[*k] == 0.0)
        .count()
}

/// No record, no reservation, no temporary file left in `out` or in the world's flight
/// directory. (With both daemons killed, iceoryx2's files of the two dead nodes stay until a
/// node of the domain next cleans up dead nodes: not checked here.)
fn nothing_left(w: &World, out: &Path) {
    let left: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".flight") || n.ends_with(".reserve") || n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "left in {}: {left:?}", out.display());
    let flight = w.flight.display().to_string();
    let records: Vec<String> = w
        .leftovers()
        .into_iter()
        .filter(|f| f.starts_with(&flight))
        .collect();
    assert!(records.is_empty(), "flight records left: {records:?}");
}

/// The trace's x̂ and v are finite on every row from the controller's first answer on.
fn estimates_finite_from_first(out: &Path) -> usize {
    let trace = Csv::read(&out.join("trace.csv"));
    let xh = trace.col("xh11");
    let v = trace.col("v1");
    let first = xh
        .iter()
        .position(|x| x.is_finite())
        .expect("the controller answered at least once");
    assert!(
        xh[first..].iter().chain(&v[first..]).all(|x| x.is_finite()),
        "x̂ or v not finite after row {first}"
    );
    trace.rows.len()
}

/// A 6 s `fuzzloop run` whose daemons named `who` are SIGKILLed about 3 s in; it must exit 3.
/// Returns the run directory and report.json.
fn run_killing_at_3s(w: &World, who: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    let out = w.out("run");
    let mut run = start_run(w, &out);
    let pids: Vec<u32> = who.iter().map(|d| child(&mut run, d)).collect();
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(3000));
    for p in pids {
        kill9(p);
    }
    let d = run.finish(Duration::from_secs(60));
    assert_eq!(d.code(), Some(3), "{}", d.stderr);
    let report = report(&out);
    (out, report)
}

#[test]
fn a_controller_killed_mid_run_leaves_its_rows_latency_and_faults_in_the_merge() {
    let _cores = CoreLock::take();
    let w = World::new("flkc");
    let (out, report) = run_killing_at_3s(&w, &["controller-daemon"]);
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("daemon_died: controller-daemon killed by signal 9"),
        "{reason}"
    );
    let t_kill = report["aborted"]["t_s"].as_f64().unwrap();
    assert!(t_kill > 1.0 && t_kill < 6.0, "killed at {t_kill}");
    // The controller's rows came from its flight record: at least every answered sample.
    let c = &report["daemons"]["controller"];
    assert!(
        c["files"]
            .as_array()
            .unwrap()
            .contains(&"controller.flight".into()),
        "{c}"
    );
    let answered = applied_before(&out, t_kill);
    let rows = c["ticks"].as_u64().unwrap() as usize;
    assert!(
        answered > 100 && rows >= answered,
        "{rows} controller rows for {answered} commands applied"
    );
    assert_eq!(estimates_finite_from_first(&out), 6000);
    // Its latency phases up to the kill, and the faults.
    for phase in ["y_oneway", "compute"] {
        let n = report["latency_ns"][phase]["count"].as_u64().unwrap_or(0) as usize;
        assert!(n >= answered, "{phase}: {n} samples for {answered} answers");
    }
    assert!(
        fault(&report, "daemon_died").is_some(),
        "{}",
        report["faults"]
    );
    assert!(
        fault(&report, "controller_lost").is_some(),
        "{}",
        report["faults"]
    );
    nothing_left(&w, &out);
}

#[test]
fn both_daemons_killed_leave_the_rows_up_to_the_kill() {
    let _cores = CoreLock::take();
    let w = World::new("flkb");
    let (out, report) = run_killing_at_3s(&w, &["plant-daemon", "controller-daemon"]);
    assert!(
        report["aborted"]["reason"]
            .as_str()
            .unwrap_or_default()
            .starts_with("daemon_died:"),
        "{}",
        report["aborted"]
    );
    // The plant's rows up to the kill, from its record, with the true state and the estimates.
    let trace = Csv::read(&out.join("trace.csv"));
    let n = trace.rows.len();
    assert!(n > 500 && n < 6000, "{n} rows");
    assert!(trace.has("x11") && trace.has("xh11"), "{:?}", trace.names);
    assert_eq!(estimates_finite_from_first(&out), n);
    let t = trace.col("t");
    assert!(t.windows(2).all(|p| p[1] > p[0]), "rows in order, none cut");
    nothing_left(&w, &out);
}

#[test]
fn daemons_run_by_hand_and_one_killed_are_merged_by_fuzzloop_merge() {
    let _cores = CoreLock::take();
    let w = World::new("flhand");
    let out = w.out("hand");
    let args = ["--example", "2", "--duration", "6s"];
    let mut ctl = w.daemon("controller-daemon", &out, &args);
    let mut plant = w.daemon("plant-daemon", &out, &args);
    plant.wait_for_stderr("accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(3000));
    ctl.kill9();
    let p = plant.finish(Duration::from_secs(60));
    assert!(p.code().is_some(), "{}", p.stderr);
    drop(ctl);
    assert!(
        out.join("controller.flight").exists(),
        "the killed daemon's record"
    );
    let mut merge = w.command("fuzzloop");
    merge.args(["merge", "--no-plots"]).arg(&out);
    let m = Daemon::spawn("fuzzloop merge", merge).finish(Duration::from_secs(60));
    assert_eq!(m.code(), Some(3), "{}\n{}", m.stdout, m.stderr);
    let report = report(&out);
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("daemon_died: controller-daemon (pid"),
        "{reason}"
    );
    assert_eq!(report["mode"], "run", "the daemons' own mode");
    let t_kill = report["aborted"]["t_s"].as_f64().unwrap();
    let answered = applied_before(&out, t_kill);
    let rows = report["daemons"]["controller"]["ticks"].as_u64().unwrap() as usize;
    assert!(
        answered > 100 && rows >= answered,
        "{rows} controller rows for {answered} commands applied"
    );
    assert_eq!(estimates_finite_from_first(&out), 6000);
    for phase in ["y_oneway", "compute", "wake"] {
        assert!(
            report["latency_ns"][phase]["count"].as_u64().unwrap_or(0) > 0,
            "{phase}: {}",
            report["latency_ns"]
        );
    }
    assert!(
        fault(&report, "daemon_died").is_some(),
        "{}",
        report["faults"]
    );
    nothing_left(&w, &out);
}

#[test]
fn the_loop_threads_take_no_page_fault_after_tick_0() {
    let _cores = CoreLock::take();
    let w = World::new("flpf");
    let out = w.out("run");
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "1", "--duration", "2s", "--no-plots"])
        .args(["--loop-name", &w.name, "--out"])
        .arg(&out);
    let d = Daemon::spawn("fuzzloop run", c).finish(Duration::from_secs(60));
    assert!(matches!(d.code(), Some(0) | Some(3)), "{}", d.stderr);
    let pf = plant_summary(&out)
        .loop_page_faults
        .expect("the plant ticked");
    let cf = controller_summary(&out)
        .loop_page_faults
        .expect("the controller answered");
    assert_eq!((pf.minor, pf.major), (0, 0), "plant loop thread");
    assert_eq!((cf.minor, cf.major), (0, 0), "controller loop thread");
    nothing_left(&w, &out);
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a pid we just found among our child's children.
    let rc = unsafe { libc::kill(pid as libc::pid_t, sig) };
    assert_eq!(rc, 0, "kill -{sig} {pid}");
}

#[test]
fn a_plant_stopped_three_times_for_40_ms_is_caught_up_and_the_run_stays_bounded() {
    // Issue 20's real stall: SIGSTOP plant-daemon for 40 ms (4 K) at t = 3, 4.5 and 6 s of a
    // real 8 s run of Example 1. Asserted: no abort, bounded, and the controller's gap rule
    // answered after each stall (the peak |v| against sim's, and why they differ, is
    // docs/timing-faults.md's, measured by hand: a test asserts no figure).
    let _cores = CoreLock::take();
    let w = World::new("stall3");
    let out = w.out("run");
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "1", "--duration", "8s", "--no-plots"])
        .args(["--loop-name", &w.name, "--out"])
        .arg(&out);
    let mut run = Daemon::spawn("fuzzloop run", c);
    let plant = child(&mut run, "plant-daemon");
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    // Tick 0 is 10 ms after the plant was accepted.
    let t0 = Instant::now() + Duration::from_millis(10);
    for at in [3.0, 4.5, 6.0] {
        let when = t0 + Duration::from_secs_f64(at);
        std::thread::sleep(when.saturating_duration_since(Instant::now()));
        signal(plant, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(40));
        signal(plant, libc::SIGCONT);
    }
    let d = run.finish(Duration::from_secs(60));
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    let report = report(&out);
    assert_eq!(report["bounded"], true, "{report}");
    assert!(report["aborted"].is_null(), "{}", report["aborted"]);
    let gaps = controller_summary(&out).fields.gaps;
    assert!(
        gaps.answers >= 3 && gaps.longest >= 30 && gaps.ticks_caught_up >= 90,
        "the gap rule after each stall: {gaps:?}"
    );
    assert!(
        gaps.aligned >= 3,
        "re-aligned after each safe gap: {gaps:?}"
    );
    nothing_left(&w, &out);
}

#[test]
fn run_inject_stalls_and_drops_at_the_daemons() {
    // Issue 20: `run --inject` in real time. The plant really stops for its stall (it sleeps;
    // the ticker then integrates the stalled ticks, held for K and then safe, as after SIGSTOP),
    // the controller really stops for its own, samples and commands are really lost. Asserted:
    // no abort, bounded, the plant safe within K ticks of each stall's start and out of it after,
    // the gap rule's answers, and each item in report.json with what the daemons counted.
    let _cores = CoreLock::take();
    let w = World::new("rtinj");
    let out = w.out("run");
    let spec = "stall-plant@2s+40ms,stall-controller@3.5s+40ms,drop-y=0.02,drop-v=0.02,seed=4";
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "1", "--duration", "5s", "--no-plots"])
        .args(["--inject", spec, "--loop-name", &w.name, "--out"])
        .arg(&out);
    let d = Daemon::spawn("fuzzloop run", c).finish(Duration::from_secs(60));
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    let report = report(&out);
    assert_eq!(report["bounded"], true, "{report}");
    assert!(report["aborted"].is_null(), "{}", report["aborted"]);
    let faults = report["faults"].as_array().unwrap();
    let injected: Vec<&str> = faults
        .iter()
        .filter(|f| f["injected"] == true)
        .map(|f| f["detail"].as_str().unwrap())
        .collect();
    assert_eq!(
        injected,
        [
            "stall-plant@2s+40ms",
            "stall-controller@3500ms+40ms",
            "drop-y=0.02",
            "drop-v=0.02"
        ]
    );
    let p = plant_summary(&out);
    let pi = p.fields.injected.expect("plant.json injected");
    let ci = controller_summary(&out)
        .fields
        .injected
        .expect("controller.json injected");
    assert_eq!(pi.spec, ci.spec);
    // Every stalled tick integrated (the stall's first one, then the ticker's skipped ones).
    assert_eq!(pi.plant_stalled, 40, "{pi:?}");
    // About 2 % of 5000 each; a tick the loaded machine skipped publishes nothing to drop.
    assert!((40..=160).contains(&pi.dropped_y), "{pi:?}");
    assert!((40..=160).contains(&pi.dropped_v), "{pi:?}");
    assert!(ci.controller_stalled >= 1, "{ci:?}");
    // Safe (v = 0) from K ticks after each stall's start to its end, and out of it after: read
    // from the commands the plant applied (its trip list keeps only the first trips and the
    // last, and a loaded machine may add trips of its own).
    let trace = Csv::read(&out.join("trace.csv"));
    let (v1, v2) = (trace.col("v1"), trace.col("v2"));
    let zero = |k: usize| v1[k] == 0.0 && v2[k] == 0.0;
    for start in [2000usize, 3500] {
        let safe = start + K as usize + 1..start + 40;
        assert!(safe.clone().all(zero), "not safe over {safe:?}");
        assert!(
            (start + 41..start + 400).any(|k| !zero(k)),
            "still safe after the stall from {start}"
        );
    }
    let gaps = controller_summary(&out).fields.gaps;
    assert!(gaps.answers >= 2 && gaps.longest >= 30, "{gaps:?}");
    nothing_left(&w, &out);
}

/// A tmpfs of `size` (`1m`) mounted for a test, unmounted when dropped.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.to_path_buf()))
    }
}

/// Another process's part in a test: fills the filesystem of `dir` and keeps it full, taking
/// every block that comes free, until stopped. Its file is removed when it stops.
struct Filler {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    full: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<u64>>,
    path: std::path::PathBuf,
}

impl Filler {
    fn start(dir: &Path) -> Filler {
        use std::io::Write;
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let full = std::sync::Arc::new(AtomicBool::new(false));
        let path = dir.join("filler.bin");
        let mut f = std::fs::File::create(&path).unwrap();
        let (s, fl) = (stop.clone(), full.clone());
        let thread = std::thread::spawn(move || {
            let chunk = vec![0x5a_u8; 4096];
            let mut held = 0u64;
            while !s.load(Ordering::Relaxed) {
                match f.write(&chunk) {
                    Ok(n) => held += n as u64,
                    Err(e) if e.raw_os_error() == Some(libc::ENOSPC) => {
                        fl.store(true, Ordering::Relaxed);
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    Err(e) => panic!("filler: {e}"),
                }
            }
            held
        });
        let t0 = Instant::now();
        while !full.load(Ordering::Relaxed) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "the disk never filled"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        Filler {
            stop,
            full,
            thread: Some(thread),
            path,
        }
    }

    /// Stops filling and gives the room back; returns the bytes it held.
    fn stop(mut self) -> u64 {
        self.halt()
    }

    fn halt(&mut self) -> u64 {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let held = self
            .thread
            .take()
            .map_or(0, |t| t.join().expect("filler thread"));
        let _ = std::fs::remove_file(&self.path);
        held
    }
}

impl Drop for Filler {
    fn drop(&mut self) {
        let _ = self.full.load(std::sync::atomic::Ordering::Relaxed);
        self.halt();
    }
}

/// Whether `path` is a whole PNG: the signature first and the IEND chunk last.
fn whole_png(path: &Path) -> bool {
    let b = std::fs::read(path).unwrap_or_default();
    b.len() > 20 && b.starts_with(b"\x89PNG\r\n\x1a\n") && b[b.len() - 8..b.len() - 4] == *b"IEND"
}

#[test]
fn a_disk_filled_during_the_run_takes_none_of_the_room_its_files_need() {
    let _cores = CoreLock::take();
    let w = World::new("flfill");
    let at = w.out("fill");
    let Some(disk) = Tmpfs::mount(&at, "64m") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let out = at.join("run");
    let mut c = w.command("fuzzloop");
    c.args(["run", "--example", "2", "--duration", "3s"])
        .args(["--loop-name", &w.name, "--out"])
        .arg(&out);
    let mut run = Daemon::spawn("fuzzloop run", c);
    run.wait_for_stderr("[plant] plant-daemon: accepted", Duration::from_secs(30));
    // From here to the end of the merge, the disk stays full: every block that comes free
    // (a reservation given back early, say) is taken at once.
    let filler = Filler::start(&at);
    let d = run.finish(Duration::from_secs(60));
    let held = filler.stop();
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    assert!(held > 1 << 20, "the filler held {held} bytes");
    assert_eq!(Csv::read(&out.join("trace.csv")).rows.len(), 3000);
    assert_eq!(Csv::read(&out.join("plant.csv")).rows.len(), 3000);
    let report = report(&out);
    assert_eq!(report["ticks"], 3000, "{report}");
    for f in ["plant.hlog", "controller.hlog", "config.toml"] {
        assert!(
            std::fs::metadata(out.join(f)).is_ok_and(|m| m.len() > 0),
            "{f}"
        );
    }
    let pngs: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    // Example 2: y1, y2, four states, the commands, the latency.
    assert_eq!(pngs.len(), 8, "{pngs:?}");
    for p in &pngs {
        assert!(whole_png(p), "{} is cut", p.display());
    }
    nothing_left(&w, &out);
    drop(disk);
}

#[test]
fn a_disk_full_at_the_merge_keeps_the_record_for_a_merge_once_there_is_room() {
    let _cores = CoreLock::take();
    let w = World::new("flmfull");
    let at = w.out("mfull");
    let Some(disk) = Tmpfs::mount(&at, "64m") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let out = at.join("hand");
    let args = ["--example", "2", "--duration", "3s"];
    let mut ctl = w.daemon("controller-daemon", &out, &args);
    let mut plant = w.daemon("plant-daemon", &out, &args);
    plant.wait_for_stderr("accepted", Duration::from_secs(30));
    // The disk fills during the run and stays full; the controller is killed 1 s in.
    let filler = Filler::start(&at);
    std::thread::sleep(Duration::from_millis(1000));
    ctl.kill9();
    let p = plant.finish(Duration::from_secs(60));
    assert!(p.code().is_some(), "{}", p.stderr);
    drop(ctl);
    // The plant's own files were written into the room it held.
    assert_eq!(Csv::read(&out.join("plant.csv")).rows.len(), 3000);
    assert!(out.join("controller.flight").exists(), "the killed record");
    // The merge has no room (what the killed controller held went to the filler): it says so,
    // leaves no file cut and keeps the record.
    let merge = || {
        let mut m = w.command("fuzzloop");
        m.args(["merge", "--no-plots"]).arg(&out);
        Daemon::spawn("fuzzloop merge", m).finish(Duration::from_secs(60))
    };
    let m = merge();
    assert_eq!(m.code(), Some(1), "{}\n{}", m.stdout, m.stderr);
    assert!(
        (m.stderr.contains("bytes free") || m.stderr.contains("No space left"))
            && m.stderr.contains(&out.display().to_string()),
        "names the file and the cause: {}",
        m.stderr
    );
    assert!(!out.join("trace.csv").exists(), "no cut trace");
    assert!(out.join("controller.flight").exists(), "the record is kept");
    // Once there is room, the same merge writes the whole run.
    filler.stop();
    let m = merge();
    assert_eq!(m.code(), Some(3), "{}\n{}", m.stdout, m.stderr);
    assert_eq!(estimates_finite_from_first(&out), 3000);
    let report = report(&out);
    assert!(
        fault(&report, "daemon_died").is_some(),
        "{}",
        report["faults"]
    );
    nothing_left(&w, &out);
    drop(disk);
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_disk_too_small_for_the_run_is_refused_before_tick_0_and_nothing_is_left() {
    let w = World::new("fltiny");
    let at = w.out("tiny");
    let Some(tiny) = Tmpfs::mount(&at, "1m") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    // A directory that does not exist yet, and the mount point itself (which does).
    for (out, kept) in [(at.join("run"), false), (at.clone(), true)] {
        let mut c = w.command("fuzzloop");
        c.args(["run", "--example", "2", "--duration", "6s"])
            .args(["--loop-name", &w.name, "--out"])
            .arg(&out);
        let d = Daemon::spawn("fuzzloop run", c).finish(Duration::from_secs(60));
        assert_eq!(d.code(), Some(1), "{}", d.stderr);
        assert!(
            d.stderr.contains(&out.display().to_string()) && d.stderr.contains("bytes"),
            "names the path and the bytes: {}",
            d.stderr
        );
        assert!(
            !d.stderr.contains("tick"),
            "refused before tick 0: {}",
            d.stderr
        );
        assert_eq!(out.exists(), kept, "{}", out.display());
    }
    // A daemon by hand refuses the same way.
    let p = w
        .daemon(
            "plant-daemon",
            &at.join("p"),
            &["--example", "2", "--duration", "6s"],
        )
        .finish(Duration::from_secs(60));
    assert_eq!(p.code(), Some(1), "{}", p.stderr);
    assert!(p.stderr.contains("bytes"), "{}", p.stderr);
    assert_eq!(
        std::fs::read_dir(&at).unwrap().count(),
        0,
        "nothing half-written in the tmpfs"
    );
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
    drop(tiny);
}

/// Example 1 with both daemons' substeps at their caps (`fuzzloop_rt::limits`): a tick's work is
/// as long as a config can make it.
fn example1_at_the_substep_caps(dir: &Path) -> std::path::PathBuf {
    let text = fuzzloop_tools::builtin::example(1).expect("example 1").1;
    let text = text
        .replacen(
            "substeps = 1          # integration substeps per tick",
            &format!(
                "substeps = {}          # integration substeps per tick",
                fuzzloop_rt::limits::MAX_CONTROLLER_SUBSTEPS
            ),
            1,
        )
        .replacen(
            "substeps = 10         # RK4 substeps per tick",
            &format!(
                "substeps = {}         # RK4 substeps per tick",
                fuzzloop_rt::limits::MAX_PLANT_SUBSTEPS
            ),
            1,
        );
    assert_eq!(text.matches("= 10000").count(), 2, "both substeps set");
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("caps.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn every_loop_answers_sigterm_promptly_with_the_substeps_at_their_caps() {
    let _cores = CoreLock::take();
    let w = World::new("capterm");
    let out = w.out("caps");
    let config = example1_at_the_substep_caps(&w.out("cfg"));
    let config = config.to_string_lossy().into_owned();
    let args = ["--config", &config, "--duration", "60s"];
    let mut ctl = w.daemon("controller-daemon", &out, &args);
    let mut plant = w.daemon("plant-daemon", &out, &args);
    plant.wait_for_stderr("accepted", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(1000));
    // Both at once, while each is inside its longest tick; each one's exit timed on its own.
    let t0 = Instant::now();
    ctl.signal(libc::SIGTERM);
    plant.signal(libc::SIGTERM);
    let mut took: [Option<Duration>; 2] = [None, None];
    while took.iter().any(Option::is_none) && t0.elapsed() < Duration::from_secs(30) {
        for (i, d) in [&mut ctl, &mut plant].into_iter().enumerate() {
            if took[i].is_none() && !d.running() {
                took[i] = Some(t0.elapsed());
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for (i, (name, d)) in [("controller-daemon", ctl), ("plant-daemon", plant)]
        .into_iter()
        .enumerate()
    {
        let done = d.finish(Duration::from_secs(30));
        assert!(
            took[i].is_some_and(|t| t < Duration::from_secs(2)),
            "{name} took {:?} to answer SIGTERM\n{}",
            took[i],
            done.stderr
        );
        assert!(
            done.code().is_some(),
            "{name} exited, not killed: {}",
            done.stderr
        );
    }
}
