//! The `expr` plant (issue 17) through the real binary: `fuzzloop sim --config
//! configs/example<n>-expr.toml` (the paper's plants written as expressions) gives the trace of
//! `fuzzloop sim --example <n>` (the built-in Rust models) to 1e-9 relative in every column, over the
//! full 20 s; `check-config` accepts the shipped expr configs; and an expr config with a bad
//! expression is refused with exit 2, the field and the position.

use fuzzloop_tests::daemon::Csv;
use fuzzloop_tests::{fuzzloop_bin, scratch_dir};
use std::path::{Path, PathBuf};
use std::process::Command;

/// `configs/<name>` of the repository.
fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name)
}

/// `fuzzloop sim <args> --no-plots --out <out>`; panics unless it exits 0.
fn sim(args: &[&str], out: &Path) -> Csv {
    let o = Command::new(fuzzloop_bin())
        .arg("sim")
        .args(args)
        .arg("--no-plots")
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "sim {args:?}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    Csv::read(&out.join("trace.csv"))
}

/// The largest |a − b| / max(1, |b|) over every cell, and where; panics if the shapes differ.
fn worst(a: &Csv, b: &Csv) -> (f64, String) {
    assert_eq!(a.names, b.names, "columns");
    assert_eq!(a.rows.len(), b.rows.len(), "rows");
    let mut w = (0.0f64, String::new());
    for (k, (ra, rb)) in a.rows.iter().zip(&b.rows).enumerate() {
        for (c, (x, y)) in ra.iter().zip(rb).enumerate() {
            let d = (x - y).abs() / y.abs().max(1.0);
            if d > w.0 || d.is_nan() {
                w = (d, format!("{} at row {k}: {x} vs {y}", a.names[c]));
            }
        }
    }
    w
}

#[test]
fn the_expr_configs_give_the_builtin_examples_traces() {
    let dir = scratch_dir("sim-expr");
    for n in ["1", "2"] {
        let expr_cfg = config(&format!("example{n}-expr.toml"));
        let expr = sim(
            &["--config", expr_cfg.to_str().unwrap()],
            &dir.join(format!("expr{n}")),
        );
        let rust = sim(&["--example", n], &dir.join(format!("rust{n}")));
        assert_eq!(rust.rows.len(), 20_000, "the full 20 s");
        let (d, at) = worst(&expr, &rust);
        eprintln!("example {n}: expr vs Rust, largest relative difference {d:e} ({at})");
        assert!(d <= 1e-9, "example {n}: {d:e} at {at}");
    }
}

#[test]
fn check_config_accepts_the_shipped_expr_configs() {
    for name in [
        "example1-expr.toml",
        "example2-expr.toml",
        "mixed-order-expr.toml",
    ] {
        let o = Command::new(fuzzloop_bin())
            .arg("check-config")
            .arg(config(name))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn a_bad_expression_is_exit_2_with_field_and_position() {
    let dir = scratch_dir("sim-expr-bad");
    let text = std::fs::read_to_string(config("example1-expr.toml")).unwrap();
    let from = "f = [\"0.5*x11^2\", \"x11*x12\"]";
    assert!(text.contains(from));
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        text.replace(from, "f = [\"0.5*x11^2\", \"x11*x33\"]"),
    )
    .unwrap();
    let o = Command::new(fuzzloop_bin())
        .arg("sim")
        .arg("--config")
        .arg(&path)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("plant.subsystem[0].f[1]: unknown variable `x33`")
            && stderr.contains("at position 5"),
        "{stderr}"
    );
    assert!(!dir.join("out").exists(), "nothing is written");
}
