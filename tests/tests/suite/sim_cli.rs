//! Command-line behaviour of `fuzzloop sim` and `fuzzloop check-config` (contract.md: usage, exit
//! codes, `--out`, the `wrote <path>` last line, trace.csv and report.json shapes). These run the
//! real binary (`target/<profile>/fuzzloop`, built on demand by [`fuzzloop_tests::fuzzloop_bin`])
//! with short durations.

use fuzzloop_tests::{fuzzloop_bin, scratch_dir};
use std::path::Path;
use std::process::{Command, Output};

fn fuzzloop(args: &[&str]) -> Output {
    Command::new(fuzzloop_bin())
        .args(args)
        .output()
        .expect("run fuzzloop")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn last_line(o: &Output) -> String {
    text(&o.stdout)
        .lines()
        .last()
        .unwrap_or_default()
        .to_string()
}

/// A copy of a built-in config with one line replaced, written to `dir`.
fn edited_config(dir: &Path, example: u8, from: &str, to: &str) -> String {
    let src =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/example{example}.toml"));
    let original = std::fs::read_to_string(&src).expect("read config");
    assert!(original.contains(from), "`{from}` not in {}", src.display());
    let path = dir.join("edited.toml");
    std::fs::write(&path, original.replacen(from, to, 1)).expect("write config");
    path.display().to_string()
}

#[test]
fn bare_number_period_exits_2_listing_the_units() {
    let o = fuzzloop(&["sim", "--period", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("ns, us, ms, s, m"), "{err}");
    assert!(o.stdout.is_empty(), "ran anyway: {}", text(&o.stdout));
}

#[test]
fn a_negative_duration_or_period_names_its_flag() {
    for (flag, value) in [("--duration", "-1s"), ("--period", "-1ms")] {
        let o = fuzzloop(&["sim", flag, value]);
        assert_eq!(o.status.code(), Some(2));
        let err = text(&o.stderr);
        assert!(err.contains(flag) && err.contains(value), "{err}");
        assert!(!err.contains("unexpected argument"), "{err}");
    }
}

#[test]
fn a_period_below_the_floor_is_refused_before_anything_is_allocated() {
    for args in [
        &["sim", "--period", "1ns"][..],
        &["sim", "--period", "3ns", "--duration", "50ms"],
        &["sim", "--duration", "100000m"],
    ] {
        let o = fuzzloop(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(
            err.contains("--period") || err.contains("--duration"),
            "{err}"
        );
    }
}

#[test]
fn example_and_config_together_exit_2() {
    let o = fuzzloop(&["sim", "--example", "1", "--config", "x.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let o = fuzzloop(&["sim", "--example", "4"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bad_config_exits_2_naming_the_field() {
    let dir = scratch_dir("bad-config");
    // A non-positive dead-zone slope (the first m_r of the file is DZ_1's).
    let cfg = edited_config(&dir, 1, "m_r = 2.0", "m_r = 0.0");
    for cmd in ["sim", "check-config"] {
        let o = if cmd == "sim" {
            fuzzloop(&[
                "sim",
                "--config",
                &cfg,
                "--out",
                &dir.join("run").display().to_string(),
            ])
        } else {
            fuzzloop(&["check-config", &cfg])
        };
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(err.contains("plant.dead_zone[0].m_r"), "{cmd}: {err}");
        assert!(err.contains("must be > 0"), "{cmd}: {err}");
    }
    assert!(!dir.join("run").exists(), "nothing may be run or written");
    // An unknown field is named too.
    let cfg = edited_config(&dir, 1, "substeps = 1", "substepz = 1");
    let o = fuzzloop(&["check-config", &cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("substepz"), "{}", text(&o.stderr));
}

#[test]
fn check_config_accepts_the_builtin_configs_and_prints_them() {
    for n in 1..=3 {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/example{n}.toml"));
        let o = fuzzloop(&["check-config", &path.display().to_string()]);
        assert_eq!(o.status.code(), Some(0), "example{n}: {}", text(&o.stderr));
        let out = text(&o.stdout);
        for needle in [
            "[run]",
            "[controller] method",
            "[plant]      model",
            "dead zone 1",
            "ok:",
        ] {
            assert!(
                out.contains(needle),
                "example{n}: `{needle}` missing in\n{out}"
            );
        }
    }
}

#[test]
fn out_is_honoured_and_wrote_is_the_last_line() {
    let dir = scratch_dir("out");
    let out = dir.join("my-run");
    let out_s = out.display().to_string();
    let o = fuzzloop(&["sim", "--example", "2", "--duration", "2s", "--out", &out_s]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert_eq!(last_line(&o), format!("wrote {out_s}"));
    let stdout = text(&o.stdout);
    assert!(stdout.contains("method semi-implicit"), "{stdout}");

    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace.csv");
    let mut lines = trace.lines();
    assert_eq!(
        lines.next(),
        Some("t,yr1,y1,yr2,y2,x11,x12,x21,x22,xh11,xh12,xh21,xh22,v1,v2,u1,u2")
    );
    assert_eq!(lines.count(), 2000, "one row per tick");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["schema_version"],
        fuzzloop_tools::runner::report::SCHEMA_VERSION
    );
    assert_eq!(report["mode"], "sim");
    assert_eq!(report["example"], "example2");
    assert_eq!(report["config"], "example2");
    assert_eq!(report["method"], "semi-implicit");
    assert_eq!(report["period_s"], 0.001);
    assert_eq!(report["duration_s"], 2.0);
    assert_eq!(report["ticks"], 2000);
    assert_eq!(report["window_s"], serde_json::json!([1.0, 2.0]));
    assert_eq!(report["bounded"], true);
    assert!(report["aborted"].is_null());
    assert_eq!(report["outputs"][1]["name"], "y2");
    assert!(report["outputs"][0]["rms_err"].is_f64());
    assert_eq!(report["observer"][3]["name"], "x22");
    assert_eq!(report["commands"][0]["name"], "v1");
    for absent in ["latency_ns", "late_commands", "overruns", "rt", "faults"] {
        assert!(report.get(absent).is_none(), "{absent} is run-only");
    }
    for png in [
        "y1.png",
        "x11.png",
        "x12.png",
        "y2.png",
        "x21.png",
        "x22.png",
        "commands.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is not a PNG");
    }
}

#[test]
fn a_config_file_run_reports_example_null_and_its_path() {
    let dir = scratch_dir("config-file");
    let cfg = edited_config(&dir, 3, "duration = \"20s\"", "duration = \"1s\"");
    let out = dir.join("run").display().to_string();
    let o = fuzzloop(&["sim", "--config", &cfg, "--out", &out, "--period", "2ms"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap())
            .unwrap();
    assert!(report["example"].is_null());
    assert_eq!(report["config"], cfg.as_str());
    assert_eq!(report["ticks"], 500);
    assert_eq!(report["period_s"], 0.002);
}

#[test]
fn an_unbounded_run_exits_3_and_still_writes_its_report() {
    let dir = scratch_dir("abort");
    // run.bound = 0.25: x_12(0) = 0.3 is already outside it, so the run stops at its first tick.
    let cfg = edited_config(
        &dir,
        1,
        "duration = \"20s\"",
        "duration = \"2s\"\nbound = 0.25",
    );
    let out = dir.join("run").display().to_string();
    let o = fuzzloop(&["sim", "--config", &cfg, "--out", &out]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    assert_eq!(last_line(&o), format!("wrote {out}"));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["bounded"], false);
    assert_eq!(report["aborted"]["t_s"], 0.0);
    let reason = report["aborted"]["reason"].as_str().unwrap();
    assert!(
        reason.contains("x12") && reason.contains("run.bound"),
        "{reason}"
    );
    assert!(
        report["outputs"][0]["max_abs_err"].is_null(),
        "no samples in the window"
    );
}

#[test]
fn a_run_that_leaves_its_bound_midway_stops_there() {
    let dir = scratch_dir("abort-midway");
    // run.bound = 0.45: every state starts inside it, and the adaptation leaves it early on.
    let cfg = edited_config(
        &dir,
        1,
        "duration = \"20s\"",
        "duration = \"2s\"\nbound = 0.45",
    );
    let out = dir.join("run");
    let o = fuzzloop(&["sim", "--config", &cfg, "--out", &out.display().to_string()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let t_s = report["aborted"]["t_s"].as_f64().unwrap();
    assert!(t_s > 0.0 && t_s < 2.0, "{t_s}");
    let ticks_run = report["ticks_run"].as_u64().unwrap();
    assert_eq!(
        ticks_run,
        (t_s / 1e-3).round() as u64,
        "rows up to the abort"
    );
    let rows = std::fs::read_to_string(out.join("trace.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as u64, ticks_run);
    assert!(
        report["aborted"]["reason"]
            .as_str()
            .unwrap()
            .contains("outside ±0.45")
    );
}

#[test]
fn a_bad_inject_item_exits_2_naming_it() {
    for bad in [
        "stall-plant@4s",
        "drop-y=1.5",
        "stall-pump@1s+1ms",
        "delay-v=3",
        "drop-y=0.1,,seed=1",
    ] {
        let o = fuzzloop(&["sim", "--duration", "1s", "--inject", bad, "--no-plots"]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        let item = bad.split(',').find(|i| err.contains(&format!("`{i}`")));
        assert!(item.is_some() || err.contains("``"), "{bad}: {err}");
    }
}

#[test]
fn run_refuses_what_it_cannot_inject_before_anything_starts() {
    let dir = scratch_dir("run-inject-refused");
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    for (args, says) in [
        // A bad item, as for sim, in both modes.
        (&["run", "--inject", "drop-y=2"][..], "`drop-y=2`"),
        (
            &["run", "--lockstep", "--inject", "stall-pump@1s+1ms"][..],
            "`stall-pump@1s+1ms`",
        ),
        // Delays run in real time too, but no longer than the plant's delay line holds.
        (&["run", "--inject", "delay-y=2s"][..], "delay line"),
        (
            &["run", "--inject", "stall-plant@1s+5ms,jitter-v=1500ms"][..],
            "delay line",
        ),
        // A plant that is not fuzzloop's cannot be made to stall or drop.
        (
            &[
                "run",
                "--plant",
                "external",
                "--inject",
                "stall-plant@1s+5ms",
            ][..],
            "--inject",
        ),
    ] {
        let mut a = args.to_vec();
        a.extend(["--duration", "1s", "--no-plots", "--out", out]);
        let o = fuzzloop(&a);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            !Path::new(out).join("config.toml").exists(),
            "{args:?} started a run"
        );
    }
}

#[test]
fn sim_inject_lists_the_injected_items_in_the_report() {
    let dir = scratch_dir("sim-inject");
    let out = dir.path().join("run");
    let o = fuzzloop(&[
        "sim",
        "--duration",
        "2s",
        "--inject",
        "stall-plant@1s+30ms,drop-y=0.05,seed=2",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let faults = report["faults"].as_array().expect("faults");
    let injected: Vec<&str> = faults
        .iter()
        .filter(|f| f["injected"] == true)
        .map(|f| f["detail"].as_str().unwrap())
        .collect();
    assert_eq!(injected, ["stall-plant@1s+30ms", "drop-y=0.05"]);
    let stall = faults
        .iter()
        .find(|f| f["detail"] == "stall-plant@1s+30ms")
        .unwrap();
    assert_eq!(
        (stall["count"].as_u64(), stall["first_tick"].as_u64()),
        (Some(30), Some(1000))
    );
    // 30 ticks past K = 10: the plant's watchdog tripped once, K ticks after the last command.
    let lost = faults
        .iter()
        .find(|f| f["kind"] == "controller_lost")
        .expect("a trip");
    assert_eq!(lost["ticks_to_safe"].as_u64(), Some(10));
    assert!(
        faults
            .iter()
            .filter(|f| f["kind"] != "controller_lost")
            .all(|f| f["injected"] == true)
    );
}

/// Issue 19: a delay sweep (fixed delay and jitter, both late policies, both delay feeds) is
/// the same twice over, apart from its wall time; the discard policy falls off the command
/// deadline's cliff and apply-next does not; sweep.md marks the cliff.
#[test]
fn a_delay_sweep_is_deterministic_and_shows_the_deadline_cliff() {
    let dir = scratch_dir("sweep-det");
    let run = |name: &str| {
        let out = dir.path().join(name);
        let o = fuzzloop(&[
            "sweep",
            "--grid",
            "delay",
            "--duration",
            "3s",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
        let mut f: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap())
                .unwrap();
        assert!(f["wall_time_s"].as_f64().unwrap() > 0.0);
        f.as_object_mut().unwrap().remove("wall_time_s");
        (f, std::fs::read_to_string(out.join("sweep.md")).unwrap())
    };
    let (a, md) = run("a");
    let (b, _) = run("b");
    assert_eq!(a, b, "two sweeps differ");
    let points = a["points"].as_array().unwrap();
    assert!(points.len() >= 30, "{}", points.len());
    let deadline = a["command_deadline_s"].as_f64().unwrap();
    let at = |fault: &str, policy: &str, feed: &str| {
        points
            .iter()
            .find(|p| p["fault"] == fault && p["late_policy"] == policy && p["delay_feed"] == feed)
            .unwrap_or_else(|| panic!("{fault} {policy} {feed}"))
    };
    // Every command late from the deadline on: discard goes safe (and Example 1 leaves its
    // bound); apply-next applies each command one tick late and tracks.
    assert!((deadline - 0.5e-3).abs() < 1e-12);
    assert!(at("delay-v=400us", "discard", "own")["bounded"] == true);
    let cliff = at("delay-v=500us", "discard", "own");
    assert!(cliff["bounded"] == false && cliff["safe_trips"].as_u64().unwrap() >= 1);
    let next = at("delay-v=1ms", "apply-next", "own");
    assert!(next["bounded"] == true && next["safe_trips"] == 0);
    assert!(md.contains("## The command-deadline cliff"), "{md}");
    assert!(
        md.contains("- `delay-v` (discard): at `delay-v=500us` (unbounded)"),
        "{md}"
    );
}

#[test]
fn sweep_writes_its_points_and_refuses_zero_repeats() {
    let dir = scratch_dir("sweep");
    let out = dir.path().join("sweep");
    let o = fuzzloop(&[
        "sweep",
        "--grid",
        "dropout",
        "--duration",
        "4s",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(f["schema_version"], 1);
    assert_eq!(f["example"], "example1");
    assert_eq!(f["baseline"]["fault"], "");
    let points = f["points"].as_array().unwrap();
    // drop-y and drop-v at 8 rates, under both late policies.
    assert_eq!(points.len(), 32);
    // With no delay every delivered command is on time: the late policy changes nothing.
    let (discard, next): (Vec<_>, Vec<_>) =
        points.iter().partition(|p| p["late_policy"] == "discard");
    assert_eq!(discard.len(), 16);
    for (a, b) in discard.iter().zip(&next) {
        assert_eq!((&a["fault"], &a["outputs"]), (&b["fault"], &b["outputs"]));
    }
    for p in points {
        assert!(p["fault"].as_str().unwrap().starts_with("drop-"));
        assert!(p["bounded"].as_bool().unwrap());
        for c in p["commands"].as_array().unwrap() {
            let (peak, max) = (
                c["peak_abs"].as_f64().unwrap(),
                c["max_abs"].as_f64().unwrap(),
            );
            assert!(peak.is_finite() && peak >= max, "{c}");
        }
    }
    assert!(
        std::fs::read_to_string(out.join("sweep.md"))
            .unwrap()
            .contains("drop-y=0.05")
    );
    assert!(out.join("sweep-dropout.png").exists());
    // `sweep --real` runs (real_delays.rs); zero repeats are refused.
    let o = fuzzloop(&["sweep", "--real", "--repeats", "0", "--no-plots"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
}

/// Issue 19: `loop.delay_feed = "applied"` runs in `sim`; any daemon run refuses it, naming the
/// field, before anything starts (exit 2). (`late_policy = "apply-next"` runs in real time too:
/// real_delays.rs.)
#[test]
fn delay_feed_applied_runs_in_sim_and_is_refused_by_the_daemons() {
    let dir = scratch_dir("late-policy");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/example1.toml"
    ))
    .unwrap();
    {
        let (setting, field) = ("delay_feed = \"applied\"", "loop.delay_feed");
        let cfg = dir.path().join(format!("{}.toml", &field[5..]));
        std::fs::write(
            &cfg,
            text.replacen("[loop]", &format!("[loop]\n{setting}"), 1),
        )
        .unwrap();
        let sim_out = dir.path().join(format!("sim-{}", &field[5..]));
        let o = fuzzloop(&[
            "sim",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "1s",
            "--no-plots",
            "--inject",
            "delay-v=800us",
            "--out",
            sim_out.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{setting}: {}",
            text_of(&o.stderr)
        );
        let run_out = dir.path().join(format!("run-{}", &field[5..]));
        let o = fuzzloop(&[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "1s",
            "--out",
            run_out.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{setting}: {}",
            text_of(&o.stderr)
        );
        assert!(text_of(&o.stderr).contains(field), "{}", text_of(&o.stderr));
    }
}

fn text_of(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}
