//! The two real daemons, `plant-daemon` and `controller-daemon`, as separate processes over real
//! iceoryx2 shared memory.
//!
//! - a lockstep run of both equals an in-process loop of the same `Controller` and `PlantSim`
//!   (the order of `fuzzloop sim`) to 1e-9, for Example 1 and Example 3;
//! - the handshake refuses a wrong period and wrong dimensions, with the message on both sides,
//!   exit 3 on both, and no loop started;
//! - a short real-time run finishes with every file and every count in place, and SIGTERM stops a
//!   run cleanly; neither leaves shared-memory files behind;
//! - a controller without a plant gives up after `--plant-timeout`; bad command lines exit 2.
//!
//! The binaries are built once per test process with a nested `cargo build`
//! (`fuzzloop_tests::daemon::bin_dir`). Every run has its own loop name and its own iceoryx2
//! prefix and root (the `FUZZLOOP_IOX_*` variables). The daemons pin cores 0 and 1, so the tests
//! that start them hold a file lock (`$TMPDIR/fuzzloop-cores.lock`) and run one at a time.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::Duration;

use fuzzloop_controller::config::{ControllerSection, ReferenceSection, build_params};
use fuzzloop_faults::AbortReason;
use fuzzloop_law::Controller;
use fuzzloop_node::files::{self, ControllerSummary, Mode, PlantSummary};
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;
use fuzzloop_tests::daemon::{CoreLock, Csv, Done};

/// One run's world ([`fuzzloop_tests::daemon::World`]: loop name, iceoryx2 prefix and root) and
/// the one output directory both daemons write into.
struct World {
    base: fuzzloop_tests::daemon::World,
    out: PathBuf,
}

impl World {
    fn new(test: &str) -> Self {
        let base = fuzzloop_tests::daemon::World::new(&format!("d-{test}"));
        let out = base.out("out");
        World { base, out }
    }

    fn command(&self, bin: &str, args: &[&str]) -> Command {
        let mut c = self.base.command(bin);
        c.args(args)
            .args(["--loop-name", &self.base.name, "--out"])
            .arg(&self.out);
        c
    }

    fn spawn(&self, bin: &str, args: &[&str]) -> Child {
        self.command(bin, args).spawn().expect("spawn daemon")
    }

    /// plant.json, read with the daemon's own type (schema version checked).
    fn plant(&self) -> PlantSummary {
        files::read(&self.out.join("plant.json")).unwrap_or_else(|e| panic!("{e}"))
    }

    /// controller.json, read with the daemon's own type (schema version checked).
    fn controller(&self) -> ControllerSummary {
        files::read(&self.out.join("controller.json")).unwrap_or_else(|e| panic!("{e}"))
    }

    fn csv(&self, role: &str) -> Csv {
        Csv::read(&self.out.join(format!("{role}.csv")))
    }

    /// Files of this world left in /dev/shm, under its root or among its flight records.
    fn leftovers(&self) -> Vec<String> {
        self.base.leftovers()
    }
}

/// Waits for a daemon for at most `limit`; kills it past that and fails.
fn finish(child: Child, limit: Duration) -> Done {
    fuzzloop_tests::external::finish(child, "daemon", limit)
}

/// The values of an in-process loop, in `fuzzloop sim`'s order: per tick, y = output, y_r,
/// record x and x̂, `step(t_k, y, v)`, `advance(t_k, T, v, u)`.
struct Reference {
    cols: HashMap<String, Vec<f64>>,
}

fn in_process(example: u8, period_s: f64, ticks: usize) -> Reference {
    let (_, text) = fuzzloop_rt::builtin::example(example).unwrap();
    let file: ConfigFile<ControllerSection, ReferenceSection, PlantSection> =
        ConfigFile::from_toml(text).unwrap();
    let params = build_params(&file.controller, &file.reference).unwrap();
    let mut c = Controller::new(&params, period_s).unwrap();
    let mut p = build_plant(&file.plant).unwrap();
    let n = c.n();
    let (mut y, mut yr, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut cols: HashMap<String, Vec<f64>> = HashMap::new();
    let xnames = p.state_names();
    for k in 0..ticks {
        let t = k as f64 * period_s;
        p.output(&mut y);
        c.reference(t, &mut yr);
        let mut push = |name: String, val: f64| cols.entry(name).or_default().push(val);
        push("t".into(), t);
        for i in 0..n {
            push(format!("y{}", i + 1), y[i]);
            push(format!("yr{}", i + 1), yr[i]);
        }
        for (name, (&x, &xh)) in xnames.iter().zip(p.state().iter().zip(c.xhat())) {
            push(name.clone(), x);
            push(name.replacen('x', "xh", 1), xh);
        }
        c.step(t, &y, &mut v).unwrap();
        p.advance(t, period_s, &v, &mut u);
        for i in 0..n {
            cols.entry(format!("v{}", i + 1)).or_default().push(v[i]);
            cols.entry(format!("u{}", i + 1)).or_default().push(u[i]);
        }
    }
    Reference { cols }
}

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: row count");
    for (k, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
            "{what}[{k}]: daemons {a}, in-process {b}"
        );
    }
}

/// Runs both daemons in lockstep and compares their files with the in-process loop.
fn lockstep_equals_in_process(example: u8, duration: &str, ticks: usize) {
    let w = World::new(&format!("lockstep{example}"));
    let ex = example.to_string();
    let args = [
        "--example",
        ex.as_str(),
        "--duration",
        duration,
        "--lockstep",
    ];
    let plant = w.spawn("plant-daemon", &args);
    let controller = w.spawn("controller-daemon", &args);
    let c = finish(controller, Duration::from_secs(60));
    let p = finish(plant, Duration::from_secs(60));
    assert_eq!(p.code(), Some(0), "plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "controller:\n{}", c.stderr);
    assert!(
        p.stdout
            .trim_end()
            .ends_with(&format!("wrote {}", w.out.display()))
    );

    let want = in_process(example, 1e-3, ticks);
    let plant_csv = w.csv("plant");
    let ctrl_csv = w.csv("controller");
    assert_eq!(plant_csv.rows.len(), ticks);
    assert_eq!(ctrl_csv.rows.len(), ticks);
    assert_close(
        "plant seq",
        &plant_csv.col("seq"),
        &(0..ticks).map(|k| k as f64).collect::<Vec<_>>(),
    );
    assert_close(
        "controller seq",
        &ctrl_csv.col("seq"),
        &plant_csv.col("seq"),
    );
    for (name, col) in &want.cols {
        if name.starts_with("xh") || name.starts_with("yr") {
            assert_close(&format!("controller {name}"), &ctrl_csv.col(name), col);
        } else {
            assert_close(&format!("plant {name}"), &plant_csv.col(name), col);
        }
        if name == "t" || name.starts_with('y') && !name.starts_with("yr") || name.starts_with('v')
        {
            assert_close(&format!("controller {name}"), &ctrl_csv.col(name), col);
        }
    }
    assert!(plant_csv.col("late").iter().all(|&l| l == 0.0));

    let pj = w.plant();
    let cj = w.controller();
    assert_eq!(pj.mode, Mode::Lockstep);
    assert_eq!(cj.mode, Mode::Lockstep);
    assert_eq!(pj.run_id, cj.run_id);
    assert_eq!(pj.ticks, ticks as u64);
    assert_eq!(pj.late_commands, 0);
    assert!(pj.aborted.is_none() && cj.aborted.is_none());
    assert_eq!(pj.latency_ns["v_oneway"].unwrap().count, ticks as u64);
    assert_eq!(cj.latency_ns["compute"].unwrap().count, ticks as u64);
    let log = fuzzloop_rt::latency::read_interval_log_file(&w.out.join("controller.hlog")).unwrap();
    assert_eq!(
        log.percentiles_by_tag().unwrap()["y_oneway"].count,
        ticks as u64
    );
    assert_eq!(w.leftovers(), Vec::<String>::new());
}

#[test]
fn lockstep_runs_equal_the_in_process_loop() {
    let _lock = CoreLock::take();
    lockstep_equals_in_process(1, "2s", 2_000);
    // Third order, one input, the Rosenbrock discretization.
    lockstep_equals_in_process(3, "1s", 1_000);
}

/// Runs a plant and a controller that must refuse each other; returns both.
fn refused(test: &str, plant_args: &[&str], controller_args: &[&str]) -> (World, Done, Done) {
    let w = World::new(test);
    let plant = w.spawn("plant-daemon", plant_args);
    let controller = w.spawn("controller-daemon", controller_args);
    let c = finish(controller, Duration::from_secs(30));
    let p = finish(plant, Duration::from_secs(30));
    assert_eq!(p.code(), Some(3), "plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(3), "controller:\n{}", c.stderr);
    let (pj, cj) = (w.plant(), w.controller());
    for (role, aborted, ticks) in [
        ("plant", &pj.aborted, pj.ticks),
        ("controller", &cj.aborted, cj.ticks),
    ] {
        let reason = aborted.as_ref().map(|a| &a.reason);
        assert!(
            matches!(reason, Some(AbortReason::ProtocolMismatch(_))),
            "{role}: {reason:?}"
        );
        assert_eq!(ticks, 0, "{role}: no loop started");
        assert_eq!(w.csv(role).rows.len(), 0, "{role}: no rows");
    }
    assert_eq!(w.leftovers(), Vec::<String>::new());
    (w, p, c)
}

#[test]
fn the_handshake_refuses_a_wrong_period_and_wrong_dimensions() {
    let _lock = CoreLock::take();
    let (_w, p, c) = refused(
        "period",
        &["--example", "1", "--period", "1ms"],
        &["--example", "1", "--period", "2ms"],
    );
    let msg = "protocol mismatch, the loop does not start: period: plant 1000000 ns, controller 2000000 ns";
    assert!(p.stderr.contains(msg), "plant:\n{}", p.stderr);
    assert!(c.stderr.contains(msg), "controller:\n{}", c.stderr);

    // Example 3 has one output and one input; Example 1 two of each.
    let (_w, p, c) = refused("dims", &["--example", "1"], &["--example", "3"]);
    let msg = "protocol mismatch, the loop does not start: outputs: plant 2, controller 1; inputs: plant 2, controller 1";
    assert!(p.stderr.contains(msg), "plant:\n{}", p.stderr);
    assert!(c.stderr.contains(msg), "controller:\n{}", c.stderr);
}

#[test]
fn a_real_time_run_writes_every_file_and_sigterm_stops_cleanly() {
    let _lock = CoreLock::take();
    // 1.5 s at 1 kHz, Example 1, default wait (predict).
    let w = World::new("realtime");
    let plant = w.spawn("plant-daemon", &["--example", "1", "--duration", "1500ms"]);
    let controller = w.spawn(
        "controller-daemon",
        &["--example", "1", "--duration", "1500ms"],
    );
    let c = finish(controller, Duration::from_secs(60));
    let p = finish(plant, Duration::from_secs(60));
    assert_eq!(p.code(), Some(0), "plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "controller:\n{}", c.stderr);
    let pj = w.plant();
    let cj = w.controller();
    assert_eq!(pj.mode, Mode::Run);
    assert_eq!(pj.ticks, 1_500, "a row per tick, skipped ones included");
    let late = pj.late_commands;
    let overruns = pj.overruns;
    // Every tick that was not skipped woke once; every tick neither skipped nor late had its
    // command's one-way latency and control delay recorded, and each late answer that came
    // (`stale_commands`: this controller answers a sample once) its control delay too; the
    // rows of the late and skipped ticks hold the previous command (`late` = 1 on the late ones,
    // `skipped` = 1 on the skipped ones).
    let stale = pj.fields.stale_commands;
    assert_eq!(pj.latency_ns["wake"].unwrap().count, 1_500 - overruns);
    assert_eq!(
        pj.latency_ns["v_oneway"].unwrap().count,
        1_500 - late - overruns
    );
    assert_eq!(
        pj.latency_ns["control_delay"].unwrap().count,
        1_500 - late - overruns + stale
    );
    let plant_csv = w.csv("plant");
    let flagged = |col: &str| plant_csv.col(col).iter().filter(|&&l| l == 1.0).count() as u64;
    assert_eq!(flagged("late"), late, "late: the late commands");
    assert_eq!(
        flagged("skipped"),
        overruns,
        "skipped: the overrun grid points"
    );
    assert!(plant_csv.rows.iter().flatten().all(|v| v.is_finite()));
    // (rt, cpu_s, faults, rejected, period_s, run_id: the typed read needs every field.)
    assert_eq!(cj.fields.method, "semi-implicit");
    assert_eq!(pj.fields.plant, "example1");
    assert_eq!(pj.run_id, cj.run_id);
    // One status line per second on stdout, JSON after its prefix.
    let status: Vec<&str> = p
        .stdout
        .lines()
        .filter(|l| l.starts_with("status "))
        .collect();
    assert!(!status.is_empty(), "{}", p.stdout);
    let v: serde_json::Value = serde_json::from_str(&status[0]["status ".len()..]).unwrap();
    assert!(v["p99_ns"]["control_delay"].is_u64(), "{v}");
    let log = fuzzloop_rt::latency::read_interval_log_file(&w.out.join("plant.hlog")).unwrap();
    let tags = log.percentiles_by_tag().unwrap();
    assert_eq!(tags["wake"].count, 1_500 - overruns);
    assert_eq!(w.leftovers(), Vec::<String>::new());
    drop(w);

    // A 60 s run stopped by SIGTERM after its first status line.
    let w = World::new("sigterm");
    let plant = w.spawn("plant-daemon", &["--example", "1", "--duration", "60s"]);
    let controller = w.spawn(
        "controller-daemon",
        &["--example", "1", "--duration", "60s"],
    );
    let mut plant = plant;
    {
        use std::io::{BufRead, BufReader};
        let out = plant.stdout.take().unwrap();
        let mut lines = BufReader::new(out).lines();
        let first = lines.next().unwrap().unwrap();
        assert!(first.starts_with("status "), "{first}");
        // Keep draining so the plant never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
    }
    for child in [&plant, &controller] {
        // SAFETY: kill(2) on the pid of a child this test started.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    }
    let c = finish(controller, Duration::from_secs(30));
    let p = finish(plant, Duration::from_secs(30));
    assert_eq!(p.code(), Some(0), "plant:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "controller:\n{}", c.stderr);
    let pj = w.plant();
    assert_eq!(pj.stopped_by.as_deref(), Some("SIGTERM"));
    let ticks = pj.ticks;
    assert!((1_000..60_000).contains(&ticks), "{ticks}");
    assert_eq!(w.csv("plant").rows.len() as u64, ticks);
    assert_eq!(w.controller().stopped_by.as_deref(), Some("SIGTERM"));
    assert_eq!(w.leftovers(), Vec::<String>::new());
}

#[test]
fn a_controller_without_a_plant_gives_up_after_the_timeout() {
    let _lock = CoreLock::take();
    let w = World::new("noplant");
    let c = finish(
        w.spawn(
            "controller-daemon",
            &["--example", "1", "--plant-timeout", "300ms"],
        ),
        Duration::from_secs(30),
    );
    assert_eq!(c.code(), Some(3), "{}", c.stderr);
    assert!(
        c.stderr
            .contains("plant_timeout: no plant announced itself"),
        "{}",
        c.stderr
    );
    let j = w.controller();
    assert!(
        matches!(
            j.aborted.map(|a| a.reason),
            Some(AbortReason::PlantTimeout(_))
        ),
        "{}",
        c.stderr
    );
    assert_eq!(w.leftovers(), Vec::<String>::new());
}

#[test]
fn a_plant_without_a_controller_gives_up_after_the_timeout() {
    let _lock = CoreLock::take();
    let w = World::new("noctl");
    let p = finish(
        w.spawn(
            "plant-daemon",
            &["--example", "1", "--controller-timeout", "300ms"],
        ),
        Duration::from_secs(30),
    );
    assert_eq!(p.code(), Some(3), "{}", p.stderr);
    assert!(
        p.stderr
            .contains("controller_timeout: no controller answered the descriptor on loop")
            && p.stderr.contains("within 300ms"),
        "{}",
        p.stderr
    );
    let j = w.plant();
    assert!(
        matches!(
            j.aborted.map(|a| a.reason),
            Some(AbortReason::ControllerTimeout(_))
        ),
        "{}",
        p.stderr
    );
    assert_eq!(j.ticks, 0);
    assert_eq!(w.leftovers(), Vec::<String>::new());
}

#[test]
fn bad_command_lines_and_configs_exit_2() {
    let w = World::new("badcli");
    for (bin, args, needle) in [
        ("plant-daemon", &["--period", "1"][..], "has no unit"),
        (
            "controller-daemon",
            &["--wait", "sleep"][..],
            "not a wait strategy",
        ),
        (
            "plant-daemon",
            &["--config", "/nonexistent/fuzzloop.toml"][..],
            "/nonexistent/fuzzloop.toml",
        ),
        (
            "controller-daemon",
            &["--period", "1s", "--duration", "1ms"][..],
            "--duration",
        ),
    ] {
        let out = w.command(bin, args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}: {stderr}");
        assert!(stderr.contains(needle), "{bin} {args:?}: {stderr}");
    }
}
