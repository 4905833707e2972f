//! Issue 19, the real-time half: `--inject delay-*` / `jitter-*` and `loop.late_policy =
//! "apply-next"` in `fuzzloop run` without `--lockstep` (plant-daemon's delay line,
//! `tools/node/src/plant_end.rs`), and `fuzzloop sweep --real`.
//!
//! The machine is shared and loaded: these check behaviour with wide margins (the delay shows in
//! the plant's stamps, which commands apply, bounded tracking), never latencies or speed.

use fuzzloop_tests::daemon::{CoreLock, Daemon, Done, World, plant_summary, report};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Example 1's config with `[loop] late_policy = policy`, written into `dir`.
fn config_with(dir: &Path, policy: &str) -> PathBuf {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/example1.toml"
    ))
    .unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!("{policy}.toml"));
    std::fs::write(
        &path,
        text.replacen(
            "[loop]",
            &format!("[loop]\nlate_policy = \"{policy}\"\n"),
            1,
        ),
    )
    .unwrap();
    path
}

/// `fuzzloop run --config cfg --duration 3s --inject spec` in real time, to its end.
fn run(w: &World, cfg: &Path, spec: &str, out: &Path) -> Done {
    let mut c = w.command("fuzzloop");
    c.args(["run", "--duration", "3s", "--no-plots", "--config"])
        .arg(cfg)
        .args(["--inject", spec, "--loop-name", &w.name, "--out"])
        .arg(out);
    Daemon::spawn("fuzzloop run", c).finish(Duration::from_secs(90))
}

/// The worst output's tail RMS error of a run's report.
fn worst_rms(r: &serde_json::Value) -> f64 {
    r["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["rms_err"].as_f64().unwrap_or(f64::INFINITY))
        .fold(0.0, f64::max)
}

#[test]
fn a_real_time_command_delay_is_held_at_the_plant_and_shows_in_its_stamps() {
    // delay-v = 300 µs under `discard`: below the 500 µs deadline, so every command that the
    // real transport delivers promptly still applies at its own tick, but never before 300 µs
    // after its publish. The plant's v_oneway and control_delay are timed to the release.
    let _cores = CoreLock::take();
    let w = World::new("rtdelay");
    let cfg = config_with(&w.out("cfg"), "discard");
    let out = w.out("run");
    let d = run(&w, &cfg, "delay-v=300us", &out);
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["bounded"], true, "{r}");
    assert!(r["aborted"].is_null(), "{}", r["aborted"]);
    // Tracking: sim's tail RMS is about 0.01; a loaded machine's late ticks cost some of it.
    assert!(worst_rms(&r) < 0.2, "{}", r["outputs"]);
    let p = plant_summary(&out);
    // iceoryx2: one clock, so the one-way figures are there (null only across clocks, zenoh).
    let one_way = p.latency_ns["v_oneway"].expect("v_oneway over one clock");
    let delay = p.latency_ns["control_delay"].expect("control_delay");
    assert!(one_way.count > 1000, "{one_way:?}");
    // hdrhistogram's buckets are within 0.1 %.
    assert!(one_way.p50 >= 299_000, "{one_way:?}");
    assert!(delay.p50 >= 299_000, "{delay:?}");
    let inj = p.fields.injected.expect("plant.json's injected");
    assert_eq!(inj.spec, "delay-v=300us");
    // Not late by its injected delay alone: none counted so.
    assert_eq!(inj.late_v, 0);
    assert_eq!(p.fields.applied_late, 0, "discard applies nothing late");
}

#[test]
fn past_the_deadline_discard_goes_safe_and_apply_next_tracks() {
    // delay-y + delay-v = 600 µs, past the 500 µs deadline: under `discard` no command ever
    // applies (the cliff: safe from tick K − 1 on, never recovered); under `apply-next` each
    // applies a tick late and the loop tracks.
    let _cores = CoreLock::take();
    let w = World::new("rtnext");
    let spec = "delay-y=300us,delay-v=300us";
    let out = w.out("discard");
    let d = run(&w, &config_with(&w.out("cfg"), "discard"), spec, &out);
    assert!(matches!(d.code(), Some(0 | 3)), "{}", d.stderr);
    let p = plant_summary(&out);
    assert_eq!(p.fields.applied_late, 0);
    // Every command late by its injected delays (Example 1 may leave its bound before 3 s).
    assert!(p.fields.injected.as_ref().unwrap().late_v > 100);
    let first = p.watchdog.first().expect("the plant went safe");
    assert_eq!(
        first.tick, 9,
        "no command ever applied: safe at the K-th tick"
    );
    assert_eq!(first.recovered_tick, None, "{:?}", p.watchdog);

    let out = w.out("apply-next");
    let d = run(&w, &config_with(&w.out("cfg"), "apply-next"), spec, &out);
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["bounded"], true, "{r}");
    assert!(worst_rms(&r) < 0.2, "{}", r["outputs"]);
    let p = plant_summary(&out);
    // Ticks apply the previous tick's command (a loaded machine overruns many: 1225 of 3000
    // was seen at load 7, so only "many" is asserted).
    assert!(p.fields.applied_late > 300, "{}", p.fields.applied_late);
    assert!(
        p.latency_ns["v_oneway"]
            .expect("v_oneway over one clock")
            .p50
            >= 599_000,
        "{:?}",
        p.latency_ns
    );
}

#[test]
fn sweep_real_runs_each_axis_point_over_the_daemons_beside_sim() {
    let _cores = CoreLock::take();
    let w = World::new("swreal");
    let out = w.out("sweep");
    let mut c = w.command("fuzzloop");
    c.args(["sweep", "--example", "1", "--grid", "dropout", "--real"])
        .args(["--duration", "2s", "--repeats", "1", "--no-plots", "--out"])
        .arg(&out);
    let d = Daemon::spawn("fuzzloop sweep", c).finish(Duration::from_secs(180));
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    assert!(d.stderr.contains("sweep --real ["), "{}", d.stderr);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let real = &j["real"];
    assert_eq!(real["repeats"], 1);
    let points = real["points"].as_array().unwrap();
    let faults: Vec<&str> = points
        .iter()
        .map(|p| p["fault"].as_str().unwrap())
        .collect();
    assert_eq!(faults, ["", "drop-y=0.1", "drop-v=0.1"]);
    for p in points {
        let sim = p["sim_rms"].as_f64().unwrap();
        let runs = p["real_rms"].as_array().unwrap();
        assert_eq!(runs.len(), 1, "{p}");
        assert!(sim > 0.0 && sim < 0.1, "{p}");
        let dir = PathBuf::from(p["dirs"][0].as_str().unwrap());
        let r = report(&dir);
        assert_eq!(r["bounded"], true, "{r}");
        // The ratio is the run's worst tail RMS over sim's (no bound on it: the machine).
        let ratio = p["ratio"].as_f64().unwrap();
        assert!(
            (ratio - worst_rms(&r) / sim).abs() < 1e-9,
            "{p}: {}",
            worst_rms(&r)
        );
    }
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(md.contains("## Over the daemons (`--real`)"), "{md}");
    assert!(md.contains("`drop-v=0.1`"), "{md}");
}
