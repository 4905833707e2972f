//! The external-plant mode without Python: `fuzzloop run --plant external` and
//! `controller-daemon` on their own, over real iceoryx2 shared memory.
//!
//! - With no plant, both wait for `--plant-timeout`, then stop with exit 3 and a message that
//!   says no plant announced itself on the loop; `run` still writes `report.json` with
//!   `"mode": "external"` and the reason.
//! - `plant-daemon`, started by the test as if it were the user's plant, closes the loop with
//!   `fuzzloop run --plant external --lockstep`: the trace, true state included (recorded from the
//!   plant's telemetry by `run`, never by the controller), equals an in-process `sim` to
//!   |a − b| ≤ 1e-12 · max(1, |b|), and the report has `"mode": "external"` and an observer.
//! - `run --plant external` prints the exact `export` lines a foreign plant needs (issue 14): the
//!   iceoryx2 prefix and root in force, this OS user's own by default, and the loop name; a
//!   `plant-daemon` given only those lines joins the loop.
//! - The command line refuses `--plant-timeout` without `--plant external`, and a config without
//!   `[plant]` for the simulated plant, pointing to `--plant external` (exit 2).
//! - The worked example of `configs/README.md` is the file `examples/python-plant/arm-controller.toml`,
//!   and `check-config` accepts it as a config for an external plant.

use std::time::Duration;

use fuzzloop_tests::daemon::Daemon;
use fuzzloop_tests::daemon::{AbortReason, controller_summary};
use fuzzloop_tests::external::{CoreLock, Csv, World, finish, json, repo, spawn};
use fuzzloop_tests::{example, run_config};

#[test]
fn controller_daemon_alone_gives_up_on_a_missing_plant_with_a_clear_message() {
    let _cores = CoreLock::take();
    let w = World::new("ctltimeout");
    let mut cmd = w.bin("controller-daemon");
    cmd.args([
        "--example",
        "1",
        "--plant-timeout",
        "1s",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(w.dir.join("out"));
    let c = finish(spawn(cmd), "controller-daemon", Duration::from_secs(30));
    assert_eq!(c.code(), Some(3), "{}", c.stderr);
    assert!(
        c.stderr.contains("waiting for a plant")
            && c.stderr.contains(&format!(
                "no plant announced itself on loop `{}` within 1s",
                w.name
            )),
        "{}",
        c.stderr
    );
    let summary = controller_summary(&w.dir.join("out"));
    let reason = summary.aborted.map(|a| a.reason);
    assert!(
        matches!(reason, Some(AbortReason::PlantTimeout(_))),
        "{reason:?}"
    );
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

#[test]
fn run_external_gives_up_on_a_missing_plant_and_still_reports() {
    let _cores = CoreLock::take();
    let w = World::new("runtimeout");
    let out = w.dir.join("out");
    let mut cmd = w.bin("fuzzloop");
    cmd.args([
        "run",
        "--plant",
        "external",
        "--plant-timeout",
        "1s",
        "--duration",
        "2s",
        "--no-plots",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(&out);
    let r = finish(spawn(cmd), "fuzzloop run", Duration::from_secs(60));
    assert_eq!(r.code(), Some(3), "{}", r.stderr);
    // run says what it waits for, and how to start the example plant.
    assert!(
        r.stderr.contains(&format!(
            "waiting up to 1s for a plant to announce itself on loop `{}`",
            w.name
        )) && r.stderr.contains("examples/python-plant/plant.py"),
        "{}",
        r.stderr
    );
    let report = json(&out.join("report.json"));
    assert_eq!(report["mode"], "external");
    // The controller's own reason, as it wrote it in controller.json.
    let reason = report["aborted"]["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("plant_timeout: no plant announced itself"),
        "{reason}"
    );
    assert_eq!(
        report["daemons"]["controller"]["aborted"]["reason"], reason,
        "the daemon that stopped the run"
    );
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

#[test]
fn plant_daemon_as_an_external_plant_in_lockstep_equals_sim_with_its_telemetry() {
    let _cores = CoreLock::take();
    let w = World::new("extlock");
    let out = w.dir.join("out");
    let mut cmd = w.bin("fuzzloop");
    cmd.args([
        "run",
        "--plant",
        "external",
        "--example",
        "1",
        "--lockstep",
        "--duration",
        "3s",
        "--no-plots",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(&out);
    let run = spawn(cmd);
    let mut plant = w.bin("plant-daemon");
    plant
        .args([
            "--example",
            "1",
            "--lockstep",
            "--duration",
            "3s",
            "--loop-name",
            &w.name,
        ])
        .arg("--out")
        .arg(w.dir.join("plant"));
    let p = finish(spawn(plant), "plant-daemon", Duration::from_secs(90));
    let r = finish(run, "fuzzloop run", Duration::from_secs(90));
    assert_eq!(
        (p.code(), r.code()),
        (Some(0), Some(0)),
        "plant stderr:\n{}\nrun stderr:\n{}",
        p.stderr,
        r.stderr
    );
    let report = json(&out.join("report.json"));
    assert_eq!(report["mode"], "external");
    assert!(
        report["observer"].is_array(),
        "telemetry gives the observer error"
    );
    assert_eq!(report["late_commands"], 0);
    assert!(out.join("telemetry.csv").exists());
    assert!(
        !out.join("plant.csv").exists(),
        "the external plant's files are its own"
    );

    let trace = Csv::read(&out.join("trace.csv"));
    let sim = run_config(
        &example(1),
        Duration::from_millis(1),
        Some(Duration::from_secs(3)),
    );
    let tr = &sim.trace;
    assert_eq!(
        trace.names,
        tr.columns(),
        "the sim's columns, true state included"
    );
    assert_eq!(trace.rows.len(), tr.len());
    for (c, name) in tr.columns().iter().enumerate() {
        for (k, (a, b)) in trace.col(name).iter().zip(tr.column(c)).enumerate() {
            assert!(
                close(*a, b),
                "{name} at tick {k}: {a} (external) vs {b} (sim)"
            );
        }
    }
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

#[test]
fn the_command_line_points_to_the_external_mode() {
    let w = World::new("extargs");
    let r = w
        .bin("fuzzloop")
        .args(["run", "--plant-timeout", "5s", "--duration", "1s"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--plant-timeout") && err.contains("--plant external"),
        "{err}"
    );

    let arm = repo().join("examples/python-plant/arm-controller.toml");
    let r = w
        .bin("fuzzloop")
        .args(["run", "--duration", "1s", "--config"])
        .arg(&arm)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no [plant] section") && err.contains("--plant external"),
        "{err}"
    );
}

#[test]
fn the_worked_example_is_the_file_and_check_config_accepts_it() {
    let readme = std::fs::read_to_string(repo().join("configs/README.md")).unwrap();
    let start = readme
        .find("## Worked example")
        .expect("configs/README.md has a worked example");
    let body = &readme[start..];
    let toml_start = body.find("```toml\n").expect("a toml block") + "```toml\n".len();
    let toml_end = toml_start + body[toml_start..].find("```").unwrap();
    let block = &body[toml_start..toml_end];
    let file =
        std::fs::read_to_string(repo().join("examples/python-plant/arm-controller.toml")).unwrap();
    // The file adds a comment header; the rest is the README's block.
    let file_body: String = file
        .lines()
        .skip_while(|l| l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        block, file_body,
        "configs/README.md's worked example differs from the file"
    );

    let w = World::new("extcheck");
    let r = w
        .bin("fuzzloop")
        .args(["check-config"])
        .arg(repo().join("examples/python-plant/arm-controller.toml"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        text.contains("[plant]      none: this is a controller config for an external plant")
            && text.contains("1 outputs, 1 inputs and period_ns = 1000000 on loop `my-arm`"),
        "{text}"
    );
}

/// The `export K=V` lines of `text`, in order.
fn export_lines(text: &str) -> Vec<(String, String)> {
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("export "))
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

#[test]
fn run_external_prints_the_lines_a_foreign_plant_needs_and_they_suffice() {
    let _cores = CoreLock::take();
    let w = World::new("extenv");
    let out = w.dir.join("out");
    let mut cmd = w.bin("fuzzloop");
    cmd.args([
        "run",
        "--plant",
        "external",
        "--example",
        "1",
        "--lockstep",
        "--duration",
        "1s",
        "--no-plots",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(&out);
    let mut run = Daemon::spawn("fuzzloop run", cmd);
    run.wait_for_stderr("export FUZZLOOP_LOOP_NAME=", Duration::from_secs(60));
    let lines = export_lines(&run.stderr());
    let want = [
        ("FUZZLOOP_IOX_PREFIX", w.prefix.clone()),
        ("FUZZLOOP_IOX_ROOT", w.root_env()),
        ("FUZZLOOP_LOOP_NAME", w.name.clone()),
    ];
    assert_eq!(
        lines,
        want.map(|(k, v)| (k.to_string(), v)).to_vec(),
        "{}",
        run.stderr()
    );
    // A plant that knows nothing but those lines joins the loop.
    let mut plant = w.bin("plant-daemon");
    plant.env_remove("FUZZLOOP_IOX_PREFIX");
    plant.env_remove("FUZZLOOP_IOX_ROOT");
    plant.envs(lines.iter().map(|(k, v)| (k, v)));
    let loop_name = &lines[2].1;
    plant
        .args(["--example", "1", "--lockstep", "--duration", "1s"])
        .args(["--loop-name", loop_name])
        .arg("--out")
        .arg(w.dir.join("plant"));
    let p = finish(spawn(plant), "plant-daemon", Duration::from_secs(90));
    let r = run.finish(Duration::from_secs(90));
    assert_eq!(
        (p.code(), r.code()),
        (Some(0), Some(0)),
        "plant stderr:\n{}\nrun stderr:\n{}",
        p.stderr,
        r.stderr
    );
    assert_eq!(json(&out.join("report.json"))["mode"], "external");

    // Without FUZZLOOP_IOX_*, the lines name this OS user's own domain (PROTOCOL.md §2).
    let mut cmd = w.bin("fuzzloop");
    cmd.env_remove("FUZZLOOP_IOX_PREFIX");
    cmd.env_remove("FUZZLOOP_IOX_ROOT");
    cmd.args([
        "run",
        "--plant",
        "external",
        "--plant-timeout",
        "1s",
        "--duration",
        "1s",
        "--no-plots",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(w.dir.join("out2"));
    let r = finish(spawn(cmd), "fuzzloop run", Duration::from_secs(60));
    assert_eq!(r.code(), Some(3), "{}", r.stderr);
    let uid = fuzzloop_tests::users::euid();
    assert_eq!(
        export_lines(&r.stderr)[..2],
        [
            (
                "FUZZLOOP_IOX_PREFIX".to_string(),
                fuzzloop_protocol::services::default_iox_prefix(uid)
            ),
            (
                "FUZZLOOP_IOX_ROOT".to_string(),
                fuzzloop_protocol::services::default_iox_root(uid)
            ),
        ],
        "{}",
        r.stderr
    );
}
