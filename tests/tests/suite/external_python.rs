//! The Python plant (`examples/python-plant/plant.py`, PyPI `iceoryx2==0.10.0`) closes the loop
//! with the Rust `controller-daemon` over real iceoryx2 shared memory.
//!
//! - **Lockstep equals `sim`.** Example 1 for 3 s: every value of the plant (y, x, v, u) and of
//!   the controller (y_r, x̂, v) equals an in-process `fuzzloop sim` of the same config to
//!   |a − b| ≤ 1e-12 · max(1, |b|). (It is in fact bit-exact: `plant.py` evaluates the model,
//!   the dead zone and RK4 in plant-daemon's floating-point order, and Python's `math.sin` is the
//!   same C library function as Rust's `f64::sin`. The tolerance allows a reordering.)
//! - **Real time tracks.** Example 1 for 5 s at 250 Hz (4 ms: a loaded CI machine
//!   stalls Python past a 1 ms loop's deadlines), the plant owning the clock: both exit 0,
//!   every value stays finite and within `run.bound`, at least half of the ticks got their
//!   command in time, and over the last half every output's RMS tracking error is at most 3× the
//!   `sim` figure over the same window. The machine is noisy (other builds share the two cores),
//!   so latency figures are not asserted; the benchmark reports them.
//! - **The worked example** of `configs/README.md` (a controller config with no `[plant]`, n = 1)
//!   tracks the Python arm in lockstep: tail error within 0.05 rad.
//! - **`fuzzloop run --plant external`** with the Python plant: in lockstep, `trace.csv` (true
//!   state from the telemetry `run` records) equals `sim` to the same 1e-12; in real time
//!   without telemetry, `trace.csv` has no `x..`/`u..` columns, `report.json` has
//!   `"observer": null` and `"mode": "external"`, the plots show the estimates alone
//!   (`xh*.png`, no `x*.png`), and the loop stays bounded and tracks as above.
//!
//! Skipped, with a message, when `python3 -c "import iceoryx2"` fails (`.ci/run` installs it;
//! `FUZZLOOP_PYTHON` may name another interpreter).

use std::time::Duration;

use fuzzloop_tests::external::{CoreLock, Csv, World, finish, json, python, repo, spawn};
use fuzzloop_tests::{example, run_config};

/// Runs controller-daemon and plant.py together; returns both finished, and the directory of the
/// controller's files.
fn pair(
    w: &World,
    py: &str,
    controller_args: &[&str],
    plant_args: &[&str],
    limit: Duration,
) -> (
    fuzzloop_tests::external::Done,
    fuzzloop_tests::external::Done,
) {
    let mut cmd = w.bin("controller-daemon");
    cmd.args(controller_args)
        .args(["--plant-timeout", "30s", "--loop-name", &w.name])
        .arg("--out")
        .arg(w.dir.join("out"));
    let controller = spawn(cmd);
    let plant = spawn(w.python_plant(py, plant_args));
    let p = finish(plant, "plant.py", limit);
    let c = finish(controller, "controller-daemon", limit);
    assert_eq!(
        (p.code(), c.code()),
        (Some(0), Some(0)),
        "exit codes\nplant.py stderr:\n{}\ncontroller stderr:\n{}",
        p.stderr,
        c.stderr
    );
    assert!(w.leftovers().is_empty(), "left behind: {:?}", w.leftovers());
    (p, c)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

#[test]
fn the_python_plant_in_lockstep_equals_sim() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("pylock");
    let csv = w.dir.join("plant.csv");
    let csv_arg = csv.to_string_lossy().into_owned();
    pair(
        &w,
        &py,
        &["--example", "1", "--lockstep", "--duration", "3s"],
        &["--lockstep", "--duration", "3s", "--csv", &csv_arg],
        Duration::from_secs(120),
    );
    let plant = Csv::read(&csv);
    let ctl = Csv::read(&w.dir.join("out/controller.csv"));
    let sim = run_config(
        &example(1),
        Duration::from_millis(1),
        Some(Duration::from_secs(3)),
    );
    let (l, tr) = (&sim.layout, &sim.trace);
    assert_eq!(
        (plant.rows.len(), ctl.rows.len(), tr.len()),
        (3000, 3000, 3000)
    );
    let mut checked = 0;
    for name in tr.columns() {
        let (file, col) = if name.starts_with("xh") || name.starts_with("yr") {
            (&ctl, ctl.col(name))
        } else {
            (&plant, plant.col(name))
        };
        let want = tr.column(tr.column_index(name).unwrap());
        for (k, (a, b)) in col.iter().zip(&want).enumerate() {
            assert!(
                close(*a, *b),
                "{name} at tick {k}: {a} (IPC) vs {b} (sim); columns {:?}",
                file.names
            );
        }
        checked += 1;
    }
    // t, 2 yr, 2 y, 4 x, 4 xh, 2 v, 2 u; and the controller's v equals what the plant applied.
    assert_eq!(checked, 1 + 2 * l.n() + 2 * l.n_states() + 2 * l.n());
    assert_eq!(ctl.col("v1"), plant.col("v1"));
    assert_eq!(
        fuzzloop_tests::daemon::controller_summary(&w.dir.join("out")).mode,
        fuzzloop_tests::daemon::Mode::Lockstep
    );
}

/// The real-time tests' period. Python keeps a 1 ms loop on a quiet machine (the benchmark and
/// `docs/` report it), but a loaded CI machine stalls it past half the deadlines (2,839 of 5,000
/// late seen); at 4 ms the 2 ms deadline leaves room for the stalls, and what is tested is that
/// the loop closes in real time and tracks, not how fast Python is.
const RT_PERIOD: &str = "4ms";
const RT_PERIOD_MS: u64 = 4;
/// Ticks of the 5 s real-time runs.
const RT_TICKS: usize = 1250;

fn tail_rms(t: &[f64], y: &[f64], yr: &[f64], from: f64) -> f64 {
    let e: Vec<f64> = t
        .iter()
        .zip(y.iter().zip(yr))
        .filter(|(t, _)| **t >= from)
        .map(|(_, (y, r))| y - r)
        .collect();
    (e.iter().map(|e| e * e).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn the_python_plant_in_real_time_stays_bounded_and_tracks() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("pyrt");
    let csv = w.dir.join("plant.csv");
    let csv_arg = csv.to_string_lossy().into_owned();
    let (p, _) = pair(
        &w,
        &py,
        &["--example", "1", "--period", RT_PERIOD, "--duration", "5s"],
        &["--period", RT_PERIOD, "--duration", "5s", "--csv", &csv_arg],
        Duration::from_secs(120),
    );
    let plant = Csv::read(&csv);
    assert_eq!(
        plant.rows.len(),
        RT_TICKS,
        "every tick is in the plant's trace"
    );
    let bound = 1e6;
    for name in ["x11", "x12", "x21", "x22", "v1", "v2"] {
        assert!(
            plant
                .col(name)
                .iter()
                .all(|v| v.is_finite() && v.abs() <= bound),
            "{name} left the bound"
        );
    }
    let late: f64 = plant.col("late").iter().sum();
    assert!(
        late < 0.5 * RT_TICKS as f64,
        "{late} of {RT_TICKS} ticks had no command in time\n{}",
        p.stderr
    );
    let ctl = Csv::read(&w.dir.join("out/controller.csv"));
    let sim = run_config(
        &example(1),
        Duration::from_millis(RT_PERIOD_MS),
        Some(Duration::from_secs(5)),
    );
    let (l, tr) = (&sim.layout, &sim.trace);
    let t_sim = tr.column(l.t());
    for i in 0..2 {
        let got = tail_rms(
            &ctl.col("t"),
            &ctl.col(&format!("y{}", i + 1)),
            &ctl.col(&format!("yr{}", i + 1)),
            2.5,
        );
        let want = tail_rms(&t_sim, &tr.column(l.y(i)), &tr.column(l.yr(i)), 2.5);
        assert!(
            got <= 3.0 * want,
            "y{}: tail RMS error {got} against sim's {want}",
            i + 1
        );
    }
}

#[test]
fn the_worked_example_controller_tracks_the_python_arm() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("pyarm");
    let config = repo().join("examples/python-plant/arm-controller.toml");
    let config = config.to_string_lossy().into_owned();
    pair(
        &w,
        &py,
        &["--config", &config, "--lockstep", "--duration", "10s"],
        &["--model", "arm", "--lockstep", "--duration", "10s"],
        Duration::from_secs(180),
    );
    let ctl = Csv::read(&w.dir.join("out/controller.csv"));
    assert_eq!(ctl.rows.len(), 10_000);
    let (t, y, yr) = (ctl.col("t"), ctl.col("y1"), ctl.col("yr1"));
    let worst = t
        .iter()
        .zip(y.iter().zip(&yr))
        .filter(|(t, _)| **t >= 5.0)
        .map(|(_, (y, r))| (y - r).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "tail |y - y_r| up to {worst} rad");
    let v_tail = t
        .iter()
        .zip(ctl.col("v1"))
        .filter(|(t, _)| **t >= 5.0)
        .map(|(_, v)| v.abs())
        .fold(0.0, f64::max);
    assert!(v_tail < 10.0, "tail |v| up to {v_tail}");
}

/// `fuzzloop run --plant external` with `run_args`, and plant.py with `plant_args`.
fn run_external(
    w: &World,
    py: &str,
    run_args: &[&str],
    plant_args: &[&str],
) -> (std::path::PathBuf, fuzzloop_tests::external::Done) {
    let out = w.dir.join("run");
    let mut cmd = w.bin("fuzzloop");
    cmd.args(["run", "--plant", "external", "--loop-name", &w.name])
        .args(run_args)
        .arg("--out")
        .arg(&out);
    let run = spawn(cmd);
    let plant = spawn(w.python_plant(py, plant_args));
    let p = finish(plant, "plant.py", Duration::from_secs(120));
    let r = finish(run, "fuzzloop run", Duration::from_secs(120));
    assert_eq!(
        (p.code(), r.code()),
        (Some(0), Some(0)),
        "plant.py stderr:\n{}\nrun stderr:\n{}",
        p.stderr,
        r.stderr
    );
    assert!(w.leftovers().is_empty(), "left behind: {:?}", w.leftovers());
    (out, r)
}

#[test]
fn run_external_with_the_python_plant_in_lockstep_equals_sim() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("runpylock");
    let (out, _) = run_external(
        &w,
        &py,
        &[
            "--example",
            "1",
            "--lockstep",
            "--duration",
            "3s",
            "--no-plots",
        ],
        &["--lockstep", "--duration", "3s"],
    );
    let report = json(&out.join("report.json"));
    assert_eq!(report["mode"], "external");
    assert!(report["observer"].is_array());
    assert_eq!(report["late_commands"], 0);
    let trace = Csv::read(&out.join("trace.csv"));
    let sim = run_config(
        &example(1),
        Duration::from_millis(1),
        Some(Duration::from_secs(3)),
    );
    let tr = &sim.trace;
    assert_eq!(trace.names, tr.columns());
    assert_eq!(trace.rows.len(), tr.len());
    for (c, name) in tr.columns().iter().enumerate() {
        for (k, (a, b)) in trace.col(name).iter().zip(tr.column(c)).enumerate() {
            assert!(
                close(*a, b),
                "{name} at tick {k}: {a} (external) vs {b} (sim)"
            );
        }
    }
}

#[test]
fn run_external_without_telemetry_reports_no_true_state_and_tracks() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("runpyrt");
    let (out, _) = run_external(
        &w,
        &py,
        &["--example", "1", "--period", RT_PERIOD, "--duration", "5s"],
        &["--no-telemetry", "--period", RT_PERIOD, "--duration", "5s"],
    );
    let report = json(&out.join("report.json"));
    assert_eq!(report["mode"], "external");
    assert!(report["observer"].is_null(), "{}", report["observer"]);
    assert_eq!(report["bounded"], true);
    assert!(report["aborted"].is_null(), "{}", report["aborted"]);
    let late = report["late_commands"].as_u64().unwrap();
    assert!(
        late < RT_TICKS as u64 / 2,
        "{late} of {RT_TICKS} ticks without a command in time"
    );
    let trace = Csv::read(&out.join("trace.csv"));
    assert_eq!(
        trace.names,
        [
            "t", "yr1", "y1", "yr2", "y2", "xh11", "xh12", "xh21", "xh22", "v1", "v2"
        ],
        "no x.. and no u.. columns, not zeros"
    );
    for f in [
        "y1.png",
        "xh11.png",
        "xh22.png",
        "commands.png",
        "latency.png",
    ] {
        assert!(out.join(f).exists(), "{f} is missing");
    }
    assert!(
        !out.join("x11.png").exists(),
        "no true-state plot without a true state"
    );
    let sim = run_config(
        &example(1),
        Duration::from_millis(RT_PERIOD_MS),
        Some(Duration::from_secs(5)),
    );
    let (l, tr) = (&sim.layout, &sim.trace);
    for (i, o) in report["outputs"].as_array().unwrap().iter().enumerate() {
        let got = o["rms_err"].as_f64().unwrap();
        let want = tail_rms(
            &tr.column(l.t()),
            &tr.column(l.y(i)),
            &tr.column(l.yr(i)),
            2.5,
        );
        assert!(
            got <= 3.0 * want,
            "y{}: tail RMS error {got} against sim's {want}",
            i + 1
        );
    }
}
