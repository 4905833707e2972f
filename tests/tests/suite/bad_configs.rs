//! Bad configs (issue 6): a table of malformed configs, each one edit away from Example 1. Every
//! one is refused with an error that names the offending field, by the in-process parser and
//! builder (`FullConfig::from_toml` + `build_loop`, what `sim`, `run` and `check-config` call) and
//! by the real `fuzzloop check-config FILE` (exit 2, the field in its message), and none of them
//! panics: the in-process path runs under `catch_unwind`, and a panicking binary would exit 101.

use fuzzloop_tests::{fuzzloop_bin, scratch_dir};
use fuzzloop_tools::builtin;
use fuzzloop_tools::sim::{FullConfig, build_loop};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::process::Command;

/// One malformed config: what it is, how it is made from Example 1's text (`from` replaced by
/// `to`; `from` must occur in the text), and the field its error must name.
struct Case {
    what: &'static str,
    from: &'static str,
    to: &'static str,
    field: &'static str,
}

const fn case(
    what: &'static str,
    from: &'static str,
    to: &'static str,
    field: &'static str,
) -> Case {
    Case {
        what,
        from,
        to,
        field,
    }
}

/// The first line of the example that the edits anchor to.
const LOOP: &str = "name = \"example1\"     # the loop's name (service names derive from it)";
const RUN: &str = "duration = \"20s\"";
const SUB0: &str = "order = 2             # m_1, the subsystem's order (eq. 1)";
/// Example 1's plant header, which the `expr` cases (issue 17) replace by an expression plant.
const PLANT: &str = "model = \"example1\"    # built-in model (spec §6, Example 1)\nx0 = [0.2, 0.3, 0.1, 0.1]   # x(0) = (x_11, x_12, x_21, x_22)\nsubsteps = 10         # RK4 substeps per tick";

/// Example 1 as an `expr` plant with the given tables after `[plant]`'s keys.
macro_rules! expr_plant {
    ($tables:expr) => {
        concat!(
            "model = \"expr\"\nx0 = [0.2, 0.3, 0.1, 0.1]\nsubsteps = 10\n",
            $tables
        )
    };
}

/// `expr_plant!` with Example 1's subsystem 2 after the given subsystem 1.
macro_rules! expr_sub1 {
    ($f:literal, $d:literal) => {
        expr_plant!(concat!(
            "[[plant.subsystem]]\nf = ",
            $f,
            "\nd = ",
            $d,
            "\n[[plant.subsystem]]\nf = [\"-x21*sin(x21)^2\", \"x22*x11*sin(x12)\"]\n"
        ))
    };
}

const FLS0: &str = "step = 1              # backstepping step j\ninputs = [[1, 1]]     # (subsystem, state), 1-based: x̂_{1,1}";

/// Every malformed config, section by section.
fn cases() -> Vec<Case> {
    [
        run_cases(),
        loop_cases(),
        controller_cases(),
        subsystem_cases(),
        reference_cases(),
        plant_cases(),
        expr_plant_cases(),
        toml_cases(),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The `[run]` section.
fn run_cases() -> Vec<Case> {
    vec![
        // [run]
        case(
            "a bare period",
            "period = \"1ms\"",
            "period = \"1\"",
            "period",
        ),
        case(
            "a period with an unknown unit",
            "period = \"1ms\"",
            "period = \"1d\"",
            "period",
        ),
        case("a negative duration", RUN, "duration = \"-5s\"", "duration"),
        case(
            "a period below the floor (10 us)",
            "period = \"1ms\"",
            "period = \"1ns\"",
            "run.period",
        ),
        case(
            "the plant's substeps beyond their cap",
            "substeps = 10         # RK4 substeps per tick",
            "substeps = 100000000000",
            "plant.substeps",
        ),
        case(
            "a plant core this machine does not have",
            LOOP,
            "name = \"example1\"\nplant_core = 9999",
            "loop.plant_core",
        ),
        case(
            "more ticks than a run records (10 h at 1 kHz)",
            RUN,
            "duration = \"601m\"",
            "run.duration",
        ),
        case(
            "a duration shorter than the period",
            RUN,
            "duration = \"0.5ms\"",
            "run.duration",
        ),
        case(
            "a negative bound",
            RUN,
            "duration = \"20s\"\nbound = -1.0",
            "run.bound",
        ),
        case(
            "a misspelt [run] key",
            RUN,
            "duration = \"20s\"\nperod = \"1ms\"",
            "perod",
        ),
        case(
            "an unknown top-level key",
            "name = \"example1\"\n",
            "name = \"example1\"\ncolour = 3\n",
            "colour",
        ),
    ]
}

/// The `[loop]` section.
fn loop_cases() -> Vec<Case> {
    vec![
        // [loop]
        case(
            "a loop name with a slash",
            LOOP,
            "name = \"a/b\"",
            "loop.name",
        ),
        case("an empty loop name", LOOP, "name = \"\"", "loop.name"),
        case(
            "both daemons on one core",
            LOOP,
            "name = \"example1\"\nplant_core = 1\ncontroller_core = 1",
            "loop.controller_core",
        ),
        case(
            "a command deadline past the period",
            LOOP,
            "name = \"example1\"\ncommand_deadline = 1.5",
            "loop.command_deadline",
        ),
        case(
            "a SCHED_FIFO priority of 120",
            LOOP,
            "name = \"example1\"\nfifo_priority = 120",
            "loop.fifo_priority",
        ),
        case(
            "a watchdog of 0 ticks",
            LOOP,
            "name = \"example1\"\nwatchdog_ticks = 0",
            "loop.watchdog_ticks",
        ),
        case(
            "a negative watchdog",
            LOOP,
            "name = \"example1\"\nwatchdog_ticks = -3",
            "watchdog_ticks",
        ),
        case(
            "a negative PM QoS bound",
            LOOP,
            "name = \"example1\"\npm_qos_us = -1",
            "loop.pm_qos_us",
        ),
        case(
            "a PM QoS bound that is neither µs nor off",
            LOOP,
            "name = \"example1\"\npm_qos_us = \"on\"",
            "pm_qos_us",
        ),
        case(
            "a PM QoS bound in fractional µs",
            LOOP,
            "name = \"example1\"\npm_qos_us = 2.5",
            "pm_qos_us",
        ),
        case(
            "a timer slack of 2 s",
            LOOP,
            "name = \"example1\"\ntimer_slack = \"2s\"",
            "loop.timer_slack",
        ),
        case(
            "an unknown wait strategy",
            LOOP,
            "name = \"example1\"\nwait = \"sleepy\"",
            "wait",
        ),
        case(
            "an unknown safe command",
            LOOP,
            "name = \"example1\"\nsafe_command = { kind = \"explode\" }",
            "safe_command",
        ),
        case(
            "a ramp without a unit",
            LOOP,
            "name = \"example1\"\nsafe_command = { kind = \"ramp\", ramp = \"50\" }",
            "safe_command",
        ),
    ]
}

/// The `[controller]` section.
fn controller_cases() -> Vec<Case> {
    vec![
        // [controller]
        case(
            "an unknown method",
            "method = \"auto\"",
            "method = \"euler\"",
            "method",
        ),
        case(
            "zero substeps",
            "substeps = 1 ",
            "substeps = 0 ",
            "controller.substeps",
        ),
        case(
            "a negative actuator limit (issue 19)",
            "substeps = 1 ",
            "substeps = 1\n[[controller.actuator]]\nmax_abs = -2.0\n[[controller.actuator]]\n",
            "controller.actuator[0].max_abs",
        ),
        case(
            "one actuator limit for two inputs",
            "substeps = 1 ",
            "substeps = 1\n[[controller.actuator]]\nmax_rate = 100.0\n",
            "controller.actuator",
        ),
        case(
            "an unknown actuator key",
            "substeps = 1 ",
            "substeps = 1\n[[controller.actuator]]\nmax = 2.0\n[[controller.actuator]]\n",
            "max",
        ),
        case(
            "an unknown actuator feed",
            "substeps = 1 ",
            "substeps = 1\nactuator_feed = \"both\"\n",
            "actuator_feed",
        ),
        case(
            "an unknown re-entry rule (issue 20)",
            LOOP,
            "name = \"example1\"\nreentry = \"jump\"",
            "reentry",
        ),
        case(
            "a re-entry widening below 1",
            LOOP,
            "name = \"example1\"\nreentry_widen = 0.5",
            "loop.reentry_widen",
        ),
        case(
            "a re-entry widening that is not finite",
            LOOP,
            "name = \"example1\"\nreentry_widen = inf",
            "loop.reentry_widen",
        ),
        case(
            "a re-entry fade over a minute",
            LOOP,
            "name = \"example1\"\nreentry_fade = \"61s\"",
            "loop.reentry_fade",
        ),
        case(
            "a negative re-entry bound",
            LOOP,
            "name = \"example1\"\nreentry_bound = -1.0",
            "loop.reentry_bound",
        ),
        case(
            "a re-entry bound that is not finite",
            LOOP,
            "name = \"example1\"\nreentry_bound = nan",
            "loop.reentry_bound",
        ),
        case(
            "a zero re-entry envelope window",
            LOOP,
            "name = \"example1\"\nreentry_envelope = \"0s\"",
            "reentry_envelope",
        ),
        case(
            "a re-entry envelope window over an hour",
            LOOP,
            "name = \"example1\"\nreentry_envelope = \"61m\"",
            "loop.reentry_envelope",
        ),
    ]
}

/// The `[[controller.subsystem]]` tables: orders, gains, initial values and the FLS.
fn subsystem_cases() -> Vec<Case> {
    vec![
        case(
            "a subsystem of order 0",
            SUB0,
            "order = 0",
            "controller.subsystem[0].order",
        ),
        case(
            "a non-Hurwitz observer gain",
            "k = [3.0, 20.0]",
            "k = [-3.0, 20.0]",
            "controller.subsystem[0].k",
        ),
        case(
            "too few design gains",
            "c = [4.0, 10.0]",
            "c = [4.0]",
            "controller.subsystem[0].c",
        ),
        case(
            "a zero adaptation gain",
            "gamma_bar = 6.0       # γ̄_1",
            "gamma_bar = 0.0       # γ̄_1",
            "controller.subsystem[0].gamma_bar",
        ),
        case(
            "a gain written as text",
            "tau = 10.0            # τ_1",
            "tau = \"ten\"           # τ_1",
            "tau",
        ),
        case(
            "a negative smoothing width",
            "varsigma = 0.01       # ς_1",
            "varsigma = -0.01      # ς_1",
            "controller.subsystem[0].varsigma",
        ),
        case(
            "an infinite observer start",
            "xhat0 = [0.0, 0.0]    # x̂_1(0)",
            "xhat0 = [inf, 0.0]    # x̂_1(0)",
            "controller.subsystem[0].xhat0[0]",
        ),
        case(
            "a membership width of 0",
            "width = 4.0           # w in μ",
            "width = 0.0           # w in μ",
            "controller.subsystem[0].fls[0].width",
        ),
        case(
            "an FLS input of a missing subsystem",
            FLS0,
            "step = 1\ninputs = [[3, 1]]",
            "controller.subsystem[0].fls[0].inputs[0]",
        ),
        case(
            "theta0 of the wrong length",
            "theta0 = [0.0, 0.0, 0.0, 0.0, 0.0]   # θ_{1,1}(0)",
            "theta0 = [0.0, 0.0]   # θ_{1,1}(0)",
            "controller.subsystem[0].fls[0].theta0",
        ),
    ]
}

/// The `[reference]` section.
fn reference_cases() -> Vec<Case> {
    vec![
        // [reference]
        case(
            "a NaN reference frequency",
            "sines = [{ amplitude = 1.0, omega = 1.0, phase = 0.0 }]   # A [-]",
            "sines = [{ amplitude = 1.0, omega = nan, phase = 0.0 }]   # A [-]",
            "reference.output[0].sines[0].omega",
        ),
        case(
            "an unknown key in a sine",
            "sines = [{ amplitude = 1.0, omega = 1.0, phase = 0.0 }]   # A [-]",
            "sines = [{ amplitude = 1.0, omega = 1.0, phase = 0.0, freq = 2.0 }]   # A [-]",
            "freq",
        ),
    ]
}

/// The `[plant]` section, built-in models.
fn plant_cases() -> Vec<Case> {
    vec![
        // [plant]
        case(
            "an unknown plant model",
            "model = \"example1\"",
            "model = \"example9\"",
            "plant.model",
        ),
        case(
            "x0 of the wrong length",
            "x0 = [0.2, 0.3, 0.1, 0.1]",
            "x0 = [0.2, 0.3]",
            "plant.x0",
        ),
        case(
            "a NaN in x0",
            "x0 = [0.2, 0.3, 0.1, 0.1]",
            "x0 = [nan, 0.3, 0.1, 0.1]",
            "plant.x0[0]",
        ),
        case(
            "zero RK4 substeps",
            "substeps = 10 ",
            "substeps = 0 ",
            "plant.substeps",
        ),
        case(
            "a dead zone of slope 0",
            "m_r = 2.0",
            "m_r = 0.0",
            "plant.dead_zone[0].m_r",
        ),
        case(
            "a missing dead-zone key",
            "b_l = 2.0             # b_2l",
            "",
            "b_l",
        ),
        case(
            "a third-order model with example 1's x0",
            "model = \"example1\"    # built-in",
            "model = \"example3\"    # built-in",
            "plant.x0",
        ),
        case(
            "an unknown [plant] key",
            "substeps = 10 ",
            "integrator = \"euler\"\nsubsteps = 10 ",
            "integrator",
        ),
    ]
}

/// The `[plant]` section with `model = "expr"`.
fn expr_plant_cases() -> Vec<Case> {
    vec![
        // [plant] model = "expr" (issue 17): one case per class of expression error, and the shape
        case(
            "an expression with a syntax error",
            PLANT,
            expr_sub1!(r#"["0.5*x11^2", "x11*"]"#, r#"["0", "0"]"#),
            "plant.subsystem[0].f[1]",
        ),
        case(
            "an expression with an unknown variable",
            PLANT,
            expr_sub1!(r#"["0.5*x11^2", "x11*x33"]"#, r#"["0", "0"]"#),
            "plant.subsystem[0].f[1]",
        ),
        case(
            "a function with the wrong arity",
            PLANT,
            expr_sub1!(r#"["0.5*x11^2", "x11"]"#, r#"["sin(x11, x12)", "0"]"#),
            "plant.subsystem[0].d[0]",
        ),
        case(
            "a state that spec §1 forbids in f_{1,1}",
            PLANT,
            expr_sub1!(r#"["x11 + x12", "x11"]"#, r#"["0", "0"]"#),
            "plant.subsystem[0].f[0]",
        ),
        case(
            "an input in a disturbance",
            PLANT,
            expr_sub1!(r#"["x11", "x11"]"#, r#"["u1", "0"]"#),
            "plant.subsystem[0].d[0]",
        ),
        case(
            "an expr plant of the wrong order",
            PLANT,
            expr_sub1!(r#"["x11", "x12", "0"]"#, r#"["0", "0", "0"]"#),
            "plant.x0",
        ),
        case(
            "a constant with a reserved name",
            PLANT,
            expr_plant!(concat!(
                "[plant.constants]\nx12 = 1.0\n",
                "[[plant.subsystem]]\nf = [\"x11\", \"x11\"]\n",
                "[[plant.subsystem]]\nf = [\"x21\", \"x21\"]\n"
            )),
            "plant.constants.x12",
        ),
        case(
            "an unknown key in a [[plant.subsystem]]",
            PLANT,
            expr_sub1!(r#"["x11", "x11"]"#, "[\"0\", \"0\"]\ng_i = \"1\""),
            "g_i",
        ),
        case(
            "equations under a built-in model",
            "substeps = 10         # RK4 substeps per tick",
            "substeps = 10\n[[plant.subsystem]]\nf = [\"0\", \"0\"]",
            "plant.subsystem",
        ),
    ]
}

/// TOML itself.
fn toml_cases() -> Vec<Case> {
    vec![
        // TOML itself
        case(
            "a key given twice",
            "k = [3.0, 20.0]",
            "k = [3.0, 20.0]\nk = [1.0, 1.0]",
            "k",
        ),
    ]
}

fn example1() -> String {
    builtin::example(1).expect("example 1").1.to_string()
}

fn make(base: &str, c: &Case) -> String {
    assert!(
        base.contains(c.from),
        "case `{}`: `{}` is not in example 1",
        c.what,
        c.from
    );
    base.replacen(c.from, c.to, 1)
}

/// Whether an error message names `field`: a dotted path (`plant.x0[0]`) must appear as it is
/// (what [`fuzzloop_rt::config::ConfigError::Invalid`] prints); a bare key is named by the TOML
/// parser, either quoted (`` unknown field `perod` ``, `` missing field `b_l` ``) or as the key of
/// the source line it shows (`12 | wait = "sleepy"`).
fn names(msg: &str, field: &str) -> bool {
    if field.contains(['.', '[']) {
        return msg.contains(field);
    }
    msg.contains(&format!("`{field}`"))
        || msg.lines().any(|l| {
            l.split_once('|')
                .is_some_and(|(_, src)| src.trim_start().starts_with(&format!("{field} =")))
        })
}

/// The in-process path: parse strictly, then build the loop as a run would.
fn in_process(text: &str) -> Result<(), String> {
    let file = FullConfig::from_toml(text).map_err(|e| e.to_string())?;
    build_loop(&file, file.run.period.as_secs_f64())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn the_table_is_large_enough_and_example_1_itself_is_accepted() {
    assert!(cases().len() >= 20, "issue 6 asks for at least 20 configs");
    assert_eq!(in_process(&example1()), Ok(()));
}

#[test]
fn every_malformed_config_is_refused_in_process_naming_its_field() {
    let base = example1();
    let mut failures = Vec::new();
    for c in cases() {
        let text = make(&base, &c);
        match catch_unwind(AssertUnwindSafe(|| in_process(&text))) {
            Err(_) => failures.push(format!("{}: PANICKED", c.what)),
            Ok(Ok(())) => failures.push(format!("{}: accepted", c.what)),
            Ok(Err(msg)) if !names(&msg, c.field) => failures.push(format!(
                "{}: error does not name `{}`: {msg}",
                c.what, c.field
            )),
            Ok(Err(_)) => {}
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_malformed_config_makes_check_config_exit_2_naming_its_field() {
    let base = example1();
    let dir = scratch_dir("bad-configs");
    let bin = fuzzloop_bin();
    let good = dir.join("good.toml");
    std::fs::write(&good, &base).unwrap();
    let ok = Command::new(bin)
        .arg("check-config")
        .arg(&good)
        .output()
        .unwrap();
    assert_eq!(
        ok.status.code(),
        Some(0),
        "example 1 must pass check-config"
    );
    let mut failures = Vec::new();
    for (i, c) in cases().iter().enumerate() {
        let path = dir.join(format!("bad{i:02}.toml"));
        std::fs::write(&path, make(&base, c)).unwrap();
        let out = Command::new(bin)
            .arg("check-config")
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        if out.status.code() != Some(2) {
            failures.push(format!(
                "{}: exit {:?} (101 is a panic), stderr: {stderr}",
                c.what,
                out.status.code()
            ));
        } else if !names(&stderr, c.field) {
            failures.push(format!(
                "{}: stderr does not name `{}`: {stderr}",
                c.what, c.field
            ));
        } else if stderr.contains("panicked") {
            failures.push(format!("{}: panicked: {stderr}", c.what));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// One validation path: each malformed config is refused by `sim --config`, `run --config` and
/// both daemons (`--config`) exactly as by `check-config`: exit 2, the same message, before
/// anything starts or is written.
#[test]
fn sim_run_and_the_daemons_refuse_each_malformed_config_as_check_config_does() {
    let base = example1();
    let dir = scratch_dir("bad-configs-all");
    let bin = fuzzloop_bin();
    let bins = fuzzloop_tests::daemon::bin_dir();
    let mut failures = Vec::new();
    let message = |out: &std::process::Output| {
        // The refusal without its program's prefix (`fuzzloop: `, `plant-daemon: `).
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        let line = text.lines().next().unwrap_or_default().to_string();
        line.split_once(": ")
            .map_or(line.clone(), |(_, rest)| rest.to_string())
    };
    for (i, c) in cases().iter().enumerate() {
        let path = dir.join(format!("bad{i:02}.toml"));
        std::fs::write(&path, make(&base, c)).unwrap();
        let out_dir = dir.join(format!("out{i:02}"));
        let check = Command::new(bin)
            .arg("check-config")
            .arg(&path)
            .output()
            .unwrap();
        let want = message(&check);
        let runs: [(&str, Command); 4] = [
            ("sim", {
                let mut c = Command::new(bin);
                c.arg("sim")
                    .arg("--config")
                    .arg(&path)
                    .arg("--out")
                    .arg(&out_dir);
                c
            }),
            ("run", {
                let mut c = Command::new(bin);
                c.arg("run")
                    .arg("--config")
                    .arg(&path)
                    .arg("--out")
                    .arg(&out_dir);
                c
            }),
            ("plant-daemon", {
                let mut c = Command::new(bins.join("plant-daemon"));
                c.arg("--config").arg(&path).arg("--out").arg(&out_dir);
                c
            }),
            ("controller-daemon", {
                let mut c = Command::new(bins.join("controller-daemon"));
                c.arg("--config").arg(&path).arg("--out").arg(&out_dir);
                c
            }),
        ];
        // Each daemon reads its own sections and the shared ones ([run], [loop]): it refuses a
        // case in those (a config it would accept for its part waits for its peer instead).
        let shared = c.field.starts_with("run.")
            || c.field.starts_with("loop.")
            || ["period", "duration"].contains(&c.field);
        let plant_part = shared || c.field.starts_with("plant.");
        let controller_part =
            shared || c.field.starts_with("controller.") || c.field.starts_with("reference.");
        for (who, mut cmd) in runs {
            if who == "plant-daemon" && !plant_part
                || who == "controller-daemon" && !controller_part
            {
                continue;
            }
            let out = cmd.output().unwrap();
            let got = message(&out);
            if out.status.code() != Some(2) {
                failures.push(format!(
                    "{}: {who} exit {:?}: {}",
                    c.what,
                    out.status.code(),
                    String::from_utf8_lossy(&out.stderr)
                ));
            } else if got != want {
                failures.push(format!(
                    "{}: {who} says `{got}`, check-config `{want}`",
                    c.what
                ));
            }
            if out_dir.exists() {
                failures.push(format!("{}: {who} wrote {}", c.what, out_dir.display()));
                let _ = std::fs::remove_dir_all(&out_dir);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
