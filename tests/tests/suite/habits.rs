//! The command-line habits of issue 18, on the real binaries: `--out` refuses a non-empty
//! directory unless `--force` (which removes fuzzloop's own stale files), the daemons refuse
//! only their own files, shell completions and a man page, the extended durations and the
//! ⌈D/T⌉ tick rule with its warning, docs/files.md in step with the CSVs a real run writes
//! (plant.csv's `late` and `skipped` split), and the progress line that leaves no stale copy
//! in a terminal of 80, 100 or 120 columns. (Isolation names are short: iceoryx2 keeps Unix
//! sockets under a root path that holds them, and a socket path has at most 108 bytes.)

use fuzzloop_tests::daemon::World;
use fuzzloop_tests::run::{Finished, Isolation, run_bins, run_to_end};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(120);

fn path_arg(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// `fuzzloop <args>` (no loop of its own: commands that end before any daemon starts).
fn fuzzloop(args: &[&str]) -> Finished {
    let mut c = Command::new(&run_bins().fuzzloop);
    c.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    run_to_end(c, TIMEOUT)
}

fn expect_exit(f: &Finished, code: i32, what: &str) {
    assert_eq!(
        f.code(),
        Some(code),
        "{what}: {:?}\nstdout:\n{}\nstderr:\n{}",
        f.status,
        f.stdout,
        f.stderr
    );
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

/// The header of a CSV file.
fn header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let first = text.lines().next().unwrap_or_default();
    first.split(',').map(str::to_string).collect()
}

/// A column of a CSV file, as numbers.
fn column(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let h: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = h
        .iter()
        .position(|c| *c == name)
        .unwrap_or_else(|| panic!("no column {name} in {}", path.display()));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

fn report(dir: &Path) -> serde_json::Value {
    fuzzloop_tests::run::read_report(dir)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn out_to_a_non_empty_dir_is_refused_by_every_command_unless_force() {
    let iso = Isolation::new("hrefuse");
    let dir = iso.dir.join("full");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("y2.png"), "an old plot").unwrap();
    let d = path_arg(&dir);
    for (sub, extra) in [
        ("sim", vec!["--duration", "100ms"]),
        ("run", vec!["--lockstep", "--duration", "100ms"]),
        ("bench", vec!["--quick"]),
        ("soak", vec!["--duration", "1s"]),
        ("sweep", vec!["--duration", "100ms"]),
    ] {
        let mut c = if matches!(sub, "run" | "soak") {
            iso.fuzzloop(sub, &[])
        } else {
            // These take no --loop-name.
            let mut c = Command::new(&run_bins().fuzzloop);
            c.arg(sub)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            c
        };
        c.args(&extra).args(["--out", d]);
        let f = run_to_end(c, TIMEOUT);
        expect_exit(&f, 2, sub);
        let err: Vec<&str> = f.stderr.lines().collect();
        assert_eq!(err.len(), 1, "{sub}: one line: {}", f.stderr);
        assert!(
            err[0].contains(d) && err[0].contains("--force") && err[0].contains("not empty"),
            "{sub}: {}",
            err[0]
        );
        assert!(f.stdout.is_empty(), "{sub} ran anyway: {}", f.stdout);
        assert_eq!(names(&dir), ["y2.png"], "{sub} touched the directory");
    }
    iso.cleanup();
}

#[test]
fn force_removes_fuzzloops_stale_files_and_leaves_the_others() {
    let iso = Isolation::new("hforce");
    let dir = iso.dir.join("reused");
    std::fs::create_dir_all(&dir).unwrap();
    // An Example 3 run's files into a directory of an earlier Example 1 run: its y2/x2* plots
    // must not stay beside the new report.
    for f in ["y2.png", "x21.png", "xh22.png", "trace.csv", "report.json"] {
        std::fs::write(dir.join(f), "stale").unwrap();
    }
    std::fs::write(dir.join("my-notes.txt"), "mine").unwrap();
    let d = path_arg(&dir);
    let f = fuzzloop(&["sim", "--example", "3", "--duration", "200ms", "--out", d]);
    expect_exit(&f, 2, "sim without --force");
    let f = fuzzloop(&[
        "sim",
        "--example",
        "3",
        "--duration",
        "200ms",
        "--out",
        d,
        "--force",
    ]);
    expect_exit(&f, 0, "sim --force");
    assert!(
        f.stderr.contains("--force: removed") && f.stderr.contains("y2.png"),
        "says what it removed: {}",
        f.stderr
    );
    let left = names(&dir);
    for stale in ["y2.png", "x21.png", "xh22.png"] {
        assert!(!left.contains(&stale.to_string()), "{stale} left: {left:?}");
    }
    assert!(left.contains(&"my-notes.txt".to_string()), "{left:?}");
    assert_eq!(report(&dir)["example"], "example3", "the new report");
    assert!(
        left.contains(&"y1.png".to_string()),
        "the new plots: {left:?}"
    );
    iso.cleanup();
}

#[test]
fn run_shares_its_dir_with_its_daemons_which_refuse_only_their_own_files() {
    let iso = Isolation::new("hdmn");
    let out = iso.dir.join("out");
    let o = path_arg(&out);
    let f = run_to_end(
        iso.fuzzloop_run(&[
            "--lockstep",
            "--duration",
            "200ms",
            "--no-plots",
            "--out",
            o,
        ]),
        TIMEOUT,
    );
    expect_exit(&f, 0, "run into a new dir (its daemons write into it too)");
    assert!(out.join("plant.csv").exists() && out.join("controller.csv").exists());
    // A second run into it is refused; with --force it runs.
    let f = run_to_end(
        iso.fuzzloop_run(&["--lockstep", "--duration", "200ms", "--out", o]),
        TIMEOUT,
    );
    expect_exit(&f, 2, "run into a used dir");
    // merge DIR writes into DIR: no refusal.
    let f = fuzzloop(&["merge", o, "--no-plots"]);
    expect_exit(&f, 0, "merge");
    assert!(f.stdout.ends_with(&format!("wrote {o}\n")), "{}", f.stdout);

    // A daemon by hand: refused where its own files are, naming them and --force.
    let w = World::new("hd");
    let plant = w.daemon(
        "plant-daemon",
        &out,
        &["--lockstep", "--controller-timeout", "1s"],
    );
    let done = plant.finish(Duration::from_secs(30));
    assert_eq!(done.code(), Some(2), "plant-daemon: {}", done.stderr);
    assert!(
        done.stderr.contains("plant.csv")
            && done.stderr.contains("--force")
            && !done.stderr.contains("controller.csv"),
        "{}",
        done.stderr
    );
    // Not refused for the other daemon's files, nor run's: it runs (and, with no controller,
    // gives up after its timeout, exit 3).
    let other = iso.dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    for f in ["controller.csv", "controller.json", "trace.csv", "y1.png"] {
        std::fs::write(other.join(f), "someone else's").unwrap();
    }
    let plant = w.daemon(
        "plant-daemon",
        &other,
        &["--lockstep", "--controller-timeout", "1s"],
    );
    let done = plant.finish(Duration::from_secs(30));
    assert_eq!(done.code(), Some(3), "plant-daemon: {}", done.stderr);
    assert!(!done.stderr.contains("already holds"), "{}", done.stderr);
    // With --force over its own files, it runs too.
    let plant = w.daemon(
        "plant-daemon",
        &out,
        &["--lockstep", "--controller-timeout", "1s", "--force"],
    );
    let done = plant.finish(Duration::from_secs(30));
    assert_eq!(
        done.code(),
        Some(3),
        "plant-daemon --force: {}",
        done.stderr
    );
    iso.cleanup();
}

#[test]
fn completions_and_the_man_page_print_to_stdout() {
    let f = fuzzloop(&["completions", "bash"]);
    expect_exit(&f, 0, "completions bash");
    assert!(
        f.stdout.contains("_fuzzloop()")
            && f.stdout.contains("check-config")
            && f.stdout.contains("--force"),
        "{}",
        &f.stdout[..f.stdout.len().min(500)]
    );
    let f = fuzzloop(&["completions", "zsh"]);
    expect_exit(&f, 0, "completions zsh");
    assert!(f.stdout.starts_with("#compdef fuzzloop"), "{}", f.stdout);
    let f = fuzzloop(&["completions", "fish"]);
    expect_exit(&f, 0, "completions fish");
    assert!(f.stdout.contains("complete -c fuzzloop"), "{}", f.stdout);
    let f = fuzzloop(&["completions", "tcsh"]);
    expect_exit(&f, 2, "an unknown shell");
    assert!(f.stdout.is_empty());

    let f = fuzzloop(&["man"]);
    expect_exit(&f, 0, "man");
    let man = &f.stdout;
    assert!(man.contains(".TH fuzzloop"), "{man}");
    // The main page lists the subcommands; each one's page follows, with its options.
    for page in [
        ".TH fuzzloop-sim",
        ".TH fuzzloop-run",
        ".TH fuzzloop-completions",
    ] {
        assert!(man.contains(page), "{page} missing");
    }
    assert!(man.contains("\\-\\-force"), "the options are in it");
    assert!(!man.contains("bench-peer"), "the hidden subcommand is not");
}

#[test]
fn extended_durations_and_the_whole_tick_rule() {
    let iso = Isolation::new("hdur");
    let out = |n: &str| iso.dir.join(n);
    // 10.5 ms at 1 ms: ⌈10.5⌉ = 11 ticks, with a warning that gives the count.
    let d = out("ceil");
    let f = fuzzloop(&[
        "sim",
        "--duration",
        "10.5ms",
        "--no-plots",
        "--out",
        path_arg(&d),
    ]);
    expect_exit(&f, 0, "sim --duration 10.5ms");
    assert!(
        f.stderr.contains("warning") && f.stderr.contains("11 ticks"),
        "{}",
        f.stderr
    );
    assert_eq!(report(&d)["ticks"], 11);
    assert_eq!(column(&d.join("trace.csv"), "t").len(), 11);
    // A whole number of periods: no warning.
    let d = out("whole");
    let f = fuzzloop(&[
        "sim",
        "--duration",
        "1s500ms",
        "--period",
        "500\u{b5}s",
        "--no-plots",
        "--out",
        path_arg(&d),
    ]);
    expect_exit(&f, 0, "compound duration, µs (U+00B5)");
    assert!(!f.stderr.contains("warning"), "{}", f.stderr);
    assert_eq!(report(&d)["ticks"], 3000);
    let d = out("mu");
    let f = fuzzloop(&[
        "sim",
        "--duration",
        "0.1s",
        "--period",
        "500\u{3bc}s",
        "--no-plots",
        "--out",
        path_arg(&d),
    ]);
    expect_exit(&f, 0, "μs (U+03BC)");
    assert_eq!(report(&d)["ticks"], 200);
    // `run` runs the same ⌈D/T⌉ ticks, warning once, and its daemons do not warn again.
    let d = out("run");
    let f = run_to_end(
        iso.fuzzloop_run(&[
            "--lockstep",
            "--duration",
            "20.5ms",
            "--no-plots",
            "--out",
            path_arg(&d),
        ]),
        TIMEOUT,
    );
    expect_exit(&f, 0, "run --duration 20.5ms");
    assert!(f.stderr.contains("running 21 ticks"), "{}", f.stderr);
    assert_eq!(
        f.stderr.matches("warning").count(),
        1,
        "one warning, none from the daemons: {}",
        f.stderr
    );
    assert_eq!(report(&d)["ticks"], 21);
    assert_eq!(column(&d.join("plant.csv"), "seq").len(), 21);

    // In a config file too: h and compound forms accepted.
    let cfg = iso.dir.join("long.toml");
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/example1.toml"),
    )
    .unwrap();
    let with = |from: &str, to: &str| {
        assert!(src.contains(from), "{from}");
        std::fs::write(&cfg, src.replacen(from, to, 1)).unwrap();
    };
    with("duration = \"20s\"", "duration = \"1h2m\"");
    let f = fuzzloop(&["check-config", path_arg(&cfg)]);
    expect_exit(&f, 0, "check-config with duration 1h2m");
    assert!(f.stdout.contains("62m"), "{}", f.stdout);
    with("duration = \"20s\"", "duration = \"1.5ns\"");
    let f = fuzzloop(&["check-config", path_arg(&cfg)]);
    expect_exit(&f, 2, "a duration of 1.5ns in a config");
    assert!(
        f.stderr.contains("whole number of nanoseconds"),
        "{}",
        f.stderr
    );

    // Refused on the command line, each with its reason.
    for (value, why) in [
        ("1.5ns", "whole number of nanoseconds"),
        ("0.5ns", "below 1ns"),
        ("1d", "unknown unit `d`"),
        ("30s1m", "largest unit first"),
        ("1m 30s", "is not a duration"),
    ] {
        let f = fuzzloop(&["sim", "--duration", value]);
        expect_exit(&f, 2, value);
        assert!(f.stderr.contains(why), "{value}: {}", f.stderr);
        assert!(f.stdout.is_empty(), "{value}: ran anyway");
    }
    iso.cleanup();
}

/// The column names docs/files.md documents for `file` (its `## \`file\`` section's table).
fn documented_columns(file: &str) -> Vec<String> {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/files.md"))
            .expect("docs/files.md");
    let heading = format!("## `{file}`");
    let start = doc
        .find(&format!("{heading}\n"))
        .unwrap_or_else(|| panic!("no section {heading} in docs/files.md"));
    let section = &doc[start + heading.len()..];
    let section = &section[..section.find("\n## ").unwrap_or(section.len())];
    section
        .lines()
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split_once('`').map(|(name, _)| name.to_string()))
        .collect()
}

/// Whether `column` is an instance of `pattern`, where `<i>` and `<j>` stand for one digit or
/// more (`xh<i><j>` matches `xh12`).
fn instance_of(column: &str, pattern: &str) -> bool {
    let mut c = column;
    let mut p = pattern;
    while !p.is_empty() {
        if let Some(rest) = p.strip_prefix("<i>").or_else(|| p.strip_prefix("<j>")) {
            let digits = c.chars().take_while(char::is_ascii_digit).count();
            // Subsystem and state numbers are single digits here (n ≤ 9, m_i ≤ 4).
            if digits == 0 {
                return false;
            }
            c = &c[1..];
            p = rest;
        } else {
            let ch = p.chars().next().unwrap();
            let Some(rest) = c.strip_prefix(ch) else {
                return false;
            };
            c = rest;
            p = &p[ch.len_utf8()..];
        }
    }
    c.is_empty()
}

#[test]
fn docs_files_lists_every_csv_column() {
    assert!(instance_of("xh12", "xh<i><j>") && !instance_of("xh1", "xh<i><j>"));
    assert!(instance_of("y2", "y<i>") && !instance_of("yr2", "y<i>"));
    let iso = Isolation::new("hdocs");
    let sim = iso.dir.join("sim");
    let f = fuzzloop(&[
        "sim",
        "--duration",
        "200ms",
        "--no-plots",
        "--out",
        path_arg(&sim),
    ]);
    expect_exit(&f, 0, "sim");
    let run = iso.dir.join("run");
    let f = run_to_end(
        iso.fuzzloop_run(&[
            "--lockstep",
            "--duration",
            "200ms",
            "--no-plots",
            "--out",
            path_arg(&run),
        ]),
        TIMEOUT,
    );
    expect_exit(&f, 0, "run --lockstep");
    // Not a terminal: the progress line is printed as plain lines, never redrawn in place.
    assert!(
        f.stderr.contains("lockstep t") && !f.stderr.contains("\x1b[2K"),
        "{}",
        f.stderr
    );
    let written: [(&str, Vec<PathBuf>); 3] = [
        (
            "trace.csv",
            vec![sim.join("trace.csv"), run.join("trace.csv")],
        ),
        ("plant.csv", vec![run.join("plant.csv")]),
        ("controller.csv", vec![run.join("controller.csv")]),
    ];
    for (file, paths) in &written {
        let documented = documented_columns(file);
        assert!(!documented.is_empty(), "{file}: nothing documented");
        let mut seen = vec![false; documented.len()];
        for p in paths {
            for col in header(p) {
                let at = documented.iter().position(|d| instance_of(&col, d));
                let at = at.unwrap_or_else(|| {
                    panic!(
                        "{}: column `{col}` is not in docs/files.md's {file}",
                        p.display()
                    )
                });
                seen[at] = true;
            }
        }
        for (d, s) in documented.iter().zip(&seen) {
            assert!(
                s,
                "docs/files.md's {file} documents `{d}`, which no writer wrote"
            );
        }
    }
    iso.cleanup();
}

/// Runs `fuzzloop run` (real time, 2 s) with stdout and stderr on a pseudo-terminal of `cols`
/// columns, and returns everything it drew, as bytes.
fn run_in_a_terminal(iso: &Isolation, out: &Path, cols: u16) -> (Option<i32>, Vec<u8>) {
    use std::io::Read;
    use std::os::fd::{FromRawFd, OwnedFd};
    let (mut master, mut slave) = (-1, -1);
    let ws = libc::winsize {
        ws_row: 50,
        ws_col: cols,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two descriptors into the ints we pass; the name is not asked for.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &ws,
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors are open and ours alone.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut cmd = iso.fuzzloop_run(&["--duration", "2s", "--no-plots", "--out", path_arg(out)]);
    cmd.stdout(Stdio::from(slave.try_clone().unwrap()))
        .stderr(Stdio::from(slave));
    let mut child = cmd.spawn().expect("start fuzzloop run");
    // Our copies of the slave are gone with `cmd`: the master reads EOF (EIO) once the run and
    // its daemons have closed theirs.
    drop(cmd);
    let reader = std::thread::spawn(move || {
        let mut f = std::fs::File::from(master);
        let mut all = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = f.read(&mut buf) {
            if n == 0 {
                break;
            }
            all.extend_from_slice(&buf[..n]);
        }
        all
    });
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIMEOUT {
            let _ = child.kill();
            panic!("fuzzloop run did not end in a terminal of {cols} columns");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    (status.code(), reader.join().unwrap())
}

#[test]
fn the_progress_line_leaves_no_stale_copy_in_a_terminal() {
    for cols in [80u16, 100, 120] {
        let iso = Isolation::new(&format!("htty{cols}"));
        let out = iso.dir.join("out");
        let (code, bytes) = run_in_a_terminal(&iso, &out, cols);
        let mut term = vt100::Parser::new(500, cols, 0);
        term.process(&bytes);
        let screen = term.screen().contents();
        assert_eq!(code, Some(0), "{cols} columns:\n{screen}");
        let progress: Vec<&str> = screen
            .lines()
            .filter(|l| l.starts_with("run t ") || l.contains("p99:"))
            .collect();
        assert_eq!(
            progress.len(),
            1,
            "{cols} columns: one progress line on screen, not {}:\n{screen}",
            progress.len()
        );
        assert!(
            screen.contains("[plant]") && screen.contains("[controller]"),
            "{cols} columns: the daemons' lines are there:\n{screen}"
        );
        // The real-time plant.csv: `late` and `skipped` sum to plant.json's counts.
        let pj = json(&out.join("plant.json"));
        let sum = |c: &str| column(&out.join("plant.csv"), c).iter().sum::<f64>() as u64;
        assert_eq!(Some(sum("late")), pj["late_commands"].as_u64(), "late");
        assert_eq!(Some(sum("skipped")), pj["overruns"].as_u64(), "skipped");
        iso.cleanup();
    }
}
