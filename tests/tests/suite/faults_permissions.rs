//! Access rights of a loop's iceoryx2 resources (issue 6, item 5; issue 14; docs/faults.md,
//! "Permissions").
//!
//! - Every shared-memory segment and every file a running loop creates is owner-only (no bit for
//!   group or others; directories at most `rwxr-x---`), iceoryx2's `global_mgmt` node counter
//!   included: iceoryx2 creates it 0666, fuzzloop sets 0600 right after (issue 14). This is what
//!   iceoryx2 0.10 does without its `dev_permissions` feature; the test fails if a crate of the
//!   workspace ever turns that feature on (it makes everything 0666/0777).
//! - With a second OS user, created for the test ([`OtherUser`], removed even on failure):
//!   that user can neither truncate nor replace the domain's node counter of a running loop,
//!   which keeps running; a domain whose node counter or root another user made, or whose
//!   counter or root is writable by others, is refused by each daemon and by `fuzzloop run`
//!   with one line naming the file and its owner or mode, exit 1 before anything runs; and that
//!   user's controller cannot join the loop even through a root opened to everyone.

use fuzzloop_tests::daemon::{CoreLock, Daemon, World, plant_summary};
use fuzzloop_tests::users::{OtherUser, euid, global_mgmt_name};
use fuzzloop_transport::domain::describe_uid;
use std::os::unix::fs::MetadataExt;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::time::Duration;

fn mode(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).map_or(0, |m| m.permissions().mode() & 0o7777)
}

/// Every entry under `dir`, with its mode.
fn walk(dir: &Path, out: &mut Vec<(String, u32, bool)>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        let is_dir = p.is_dir();
        out.push((p.display().to_string(), mode(&p), is_dir));
        if is_dir {
            walk(&p, out);
        }
    }
}

#[test]
fn a_running_loop_s_shared_memory_and_files_are_owner_only() {
    let _cores = CoreLock::take();
    let w = World::new("perm");
    let (po, co) = (w.out("plant"), w.out("ctl"));
    // Long runs, stopped by SIGINT once the snapshot is taken: the snapshot must see the loop
    // running, however slowly this machine starts processes or wakes this test up.
    let mut ctl = w.daemon(
        "controller-daemon",
        &co,
        &["--example", "1", "--duration", "60s"],
    );
    let mut plant = w.daemon(
        "plant-daemon",
        &po,
        &["--example", "1", "--duration", "60s"],
    );
    // The first status line is at t = 0.999 s.
    plant.wait_for_time(0.5, Duration::from_secs(30));
    ctl.wait_for_time(0.5, Duration::from_secs(10));
    let mut shm = Vec::new();
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.starts_with(&w.prefix) {
            shm.push((n, mode(&e.path())));
        }
    }
    let mut files = Vec::new();
    walk(&w.root, &mut files);
    let still_running = (plant.running(), ctl.running());
    plant.signal(libc::SIGINT);
    ctl.signal(libc::SIGINT);
    let (p, c) = (
        plant.finish(Duration::from_secs(30)),
        ctl.finish(Duration::from_secs(30)),
    );
    assert_eq!(
        still_running,
        (true, true),
        "the snapshot must be of a running loop\n{}\n{}",
        p.stderr,
        c.stderr
    );
    assert_eq!(
        (p.code(), c.code()),
        (Some(0), Some(0)),
        "{}\n{}",
        p.stderr,
        c.stderr
    );

    assert!(
        shm.len() >= 10,
        "the loop's segments: {shm:?}\nall of /dev/shm: {:?}\nplant:\n{}\ncontroller:\n{}",
        std::fs::read_dir("/dev/shm")
            .map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>()),
        p.stderr,
        c.stderr
    );
    assert!(
        shm.iter().any(|(n, _)| n.ends_with(".global_mgmt")),
        "the domain's node counter: {shm:?}"
    );
    let mut open = Vec::new();
    for (n, m) in &shm {
        // iceoryx2's node counter too: it makes it 0666, fuzzloop 0600 (issue 14).
        if m & 0o077 != 0 {
            open.push(format!("/dev/shm/{n} {m:o}"));
        }
    }
    assert!(
        files.iter().any(|(_, _, d)| !d),
        "the root's files: {files:?}"
    );
    for (p, m, is_dir) in &files {
        let allowed = if *is_dir { 0o750 } else { 0o700 };
        if m & !allowed & 0o777 != 0 {
            open.push(format!("{p} {m:o}"));
        }
    }
    assert!(
        open.is_empty(),
        "open to group or others:\n{}",
        open.join("\n")
    );
}

#[test]
fn another_user_cannot_join_a_loop_even_through_a_world_writable_root() {
    let _cores = CoreLock::take();
    let other = OtherUser::create("join");
    let w = World::new("perm2");
    let po = w.out("plant");
    let mut plant = w.daemon("plant-daemon", &po, &["--example", "1", "--duration", "3s"]);
    plant.wait_for_stderr("waiting for a controller", Duration::from_secs(30));
    // Open the root to everyone, as a careless shared set-up would.
    for d in ["", "services", "nodes"] {
        let p = w.root.join(d);
        let _ = std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o1777));
    }
    let out = std::env::temp_dir().join(format!("fuzzloop-perm2-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let c = w.command("controller-daemon");
    let bin = c.get_program().to_string_lossy().into_owned();
    let mut intruder = other.command(&bin);
    intruder
        .args([
            "--example",
            "1",
            "--duration",
            "3s",
            "--plant-timeout",
            "2s",
        ])
        .args(["--loop-name", &w.name, "--out"])
        .arg(&out)
        .envs(
            c.get_envs()
                .filter_map(|(k, v)| v.map(|v| (k.to_owned(), v.to_owned()))),
        );
    let intruder = Daemon::spawn("controller-daemon as another user", intruder)
        .finish(Duration::from_secs(30));
    assert_eq!(intruder.code(), Some(1), "{}", intruder.stderr);
    // Its own domain check refuses a root it does not own (before iceoryx2's file modes would).
    assert!(
        intruder.stderr.contains(&format!(
            "refusing the iceoryx2 domain: {}/ is owned by {}",
            w.root.display(),
            describe_uid(euid())
        )),
        "{}",
        intruder.stderr
    );
    // The plant never got a controller from another user.
    plant.signal(libc::SIGTERM);
    let p = plant.finish(Duration::from_secs(30));
    assert_eq!(p.code(), Some(0), "{}", p.stderr);
    let pj = plant_summary(&po);
    assert_eq!(pj.ticks, 0, "{pj:?}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn another_user_can_neither_truncate_nor_replace_the_node_counter_of_a_running_loop() {
    let _cores = CoreLock::take();
    let other = OtherUser::create("trunc");
    let w = World::new("perm3");
    let (po, co) = (w.out("plant"), w.out("ctl"));
    let mut ctl = w.daemon(
        "controller-daemon",
        &co,
        &["--example", "1", "--duration", "60s"],
    );
    let mut plant = w.daemon(
        "plant-daemon",
        &po,
        &["--example", "1", "--duration", "60s"],
    );
    plant.wait_for_time(0.5, Duration::from_secs(30));
    let counter = std::path::PathBuf::from("/dev/shm").join(global_mgmt_name(&w.prefix));
    let meta = std::fs::metadata(&counter).unwrap();
    let (uid, m, len) = (meta.uid(), meta.mode() & 0o7777, meta.len());
    // What an attacker of another user tries: truncate it, write it, remove it, replace it.
    let f = counter.display().to_string();
    let attempts = [
        ("truncate", format!("truncate -s 0 '{f}'")),
        ("write", format!("printf x > '{f}'")),
        ("remove", format!("rm -f '{f}'")),
        (
            "replace",
            format!("t=$(mktemp) && mv -f \"$t\" '{f}'; r=$?; rm -f \"$t\"; exit $r"),
        ),
    ];
    let results: Vec<_> = attempts
        .iter()
        .map(|(what, script)| (*what, other.sh(script)))
        .collect();
    let after = std::fs::metadata(&counter).map(|m| (m.uid(), m.len()));
    let t_attack = plant.status().map_or(0.0, |s| s.t_s);
    // The loop keeps running after the attempts.
    plant.wait_for_time(t_attack + 0.5, Duration::from_secs(30));
    plant.signal(libc::SIGINT);
    ctl.signal(libc::SIGINT);
    let (p, c) = (
        plant.finish(Duration::from_secs(30)),
        ctl.finish(Duration::from_secs(30)),
    );
    assert_eq!(
        (uid, m),
        (euid(), 0o600),
        "the counter {f} is the loop's user's, 0600"
    );
    for (what, out) in &results {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success()
                && (err.contains("Permission denied") || err.contains("Operation not permitted")),
            "another user's {what} of {f} must be refused: {out:?}"
        );
    }
    assert_eq!(after.ok(), Some((euid(), len)), "{f} is untouched");
    assert_eq!(
        (p.code(), c.code()),
        (Some(0), Some(0)),
        "{}\n{}",
        p.stderr,
        c.stderr
    );
    let pj = plant_summary(&po);
    assert!(
        pj.ticks as f64 * 1e-3 >= t_attack + 0.5 - 1e-9,
        "ticked past the attack at {t_attack} s: {pj:?}"
    );
}

/// How a domain is spoiled before a daemon starts, for the refusal test.
enum Spoil {
    /// The other user creates the node counter.
    CounterByOther,
    /// This user creates it, world-writable (as iceoryx2 does, without fuzzloop's chmod).
    CounterWorldWritable,
    /// The other user creates the root directory.
    RootByOther,
    /// This user's root, world-writable.
    RootWorldWritable,
}

#[test]
fn a_domain_another_user_holds_or_can_write_is_refused_before_anything_runs() {
    let _cores = CoreLock::take();
    let other = OtherUser::create("squat");
    let cases = [
        (Spoil::CounterByOther, "plant-daemon"),
        (Spoil::CounterByOther, "fuzzloop"),
        (Spoil::CounterWorldWritable, "controller-daemon"),
        (Spoil::RootByOther, "plant-daemon"),
        (Spoil::RootWorldWritable, "fuzzloop"),
    ];
    for (i, (spoil, bin)) in cases.iter().enumerate() {
        let w = World::new(&format!("sq{i}"));
        let counter = std::path::PathBuf::from("/dev/shm").join(global_mgmt_name(&w.prefix));
        let root = format!("{}/", w.root.display());
        let c = counter.display().to_string();
        let (path, problem) = match spoil {
            Spoil::CounterByOther => {
                let o = other.sh(&format!("printf '%016d' 0 > '{c}'"));
                assert!(o.status.success(), "{o:?}");
                (c, format!("is owned by {}", describe_uid(other.uid)))
            }
            Spoil::CounterWorldWritable => {
                std::fs::write(&counter, [0u8; 16]).unwrap();
                std::fs::set_permissions(&counter, std::fs::Permissions::from_mode(0o666)).unwrap();
                (c, "is writable by group or others (mode 666)".to_string())
            }
            Spoil::RootByOther => {
                std::fs::remove_dir_all(&w.root).unwrap();
                let o = other.sh(&format!("mkdir -m 755 '{}'", w.root.display()));
                assert!(o.status.success(), "{o:?}");
                (root, format!("is owned by {}", describe_uid(other.uid)))
            }
            Spoil::RootWorldWritable => {
                std::fs::set_permissions(&w.root, std::fs::Permissions::from_mode(0o777)).unwrap();
                (
                    root,
                    "is writable by group or others (mode 777)".to_string(),
                )
            }
        };
        let out = w.out("run");
        let mut cmd = w.command(bin);
        if *bin == "fuzzloop" {
            cmd.args(["run", "--example", "1", "--duration", "1s", "--no-plots"]);
        } else {
            cmd.args(["--example", "1", "--duration", "1s"]);
        }
        cmd.args(["--loop-name", &w.name, "--out"]).arg(&out);
        let d = Daemon::spawn(bin, cmd).finish(Duration::from_secs(30));
        let line = format!("refusing the iceoryx2 domain: {path} {problem}");
        let lines: Vec<&str> = d.stderr.lines().filter(|l| l.contains(&line)).collect();
        assert_eq!(d.code(), Some(1), "case {i} {bin}: {}", d.stderr);
        assert_eq!(
            lines.len(),
            1,
            "case {i} {bin}: one line {line:?} in\n{}",
            d.stderr
        );
        assert!(
            !d.stderr.contains("started plant-daemon") && !out.join("plant.csv").exists(),
            "case {i} {bin}: nothing ran\n{}",
            d.stderr
        );
    }
}
