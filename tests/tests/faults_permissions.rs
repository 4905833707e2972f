//! Access rights of a loop's iceoryx2 resources (issue 6, item 5; docs/faults.md, "Permissions").
//!
//! - Every shared-memory segment and every file a running loop creates is owner-only (no bit for
//!   group or others; directories at most `rwxr-x---`). Only iceoryx2's 16-byte `global_mgmt`
//!   node counter is world-writable. This is what iceoryx2 0.10 does without its
//!   `dev_permissions` feature; the test fails if a crate of the workspace ever turns that
//!   feature on (it makes everything 0666/0777).
//! - Ignored by default (it needs root and the account `nobody`): a process of another user
//!   cannot join the loop, even with the root directory opened to everyone. Run it with
//!   `cargo test -p fuzzloop-tests --test faults_permissions -- --ignored` as root.

use fuzzloop_tests::daemon::{CoreLock, Daemon, World, plant_summary};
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
    let mut open = Vec::new();
    for (n, m) in &shm {
        if n.ends_with(".global_mgmt") {
            continue; // iceoryx2's node counter, 0666 by design (docs/faults.md)
        }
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
#[ignore = "needs root and the account `nobody`: run with -- --ignored as root"]
fn another_user_cannot_join_a_loop_even_through_a_world_writable_root() {
    // SAFETY: getuid has no preconditions.
    assert_eq!(unsafe { libc::getuid() }, 0, "run this test as root");
    let _cores = CoreLock::take();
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
    let bin = c.get_program().to_owned();
    // setpriv runs the daemon as nobody (uid and gid 65534, no supplementary groups).
    let mut as_nobody = std::process::Command::new("setpriv");
    as_nobody
        .args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .arg(bin)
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
        )
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let intruder =
        Daemon::spawn("controller-daemon as nobody", as_nobody).finish(Duration::from_secs(30));
    assert_ne!(intruder.code(), Some(0), "{}", intruder.stderr);
    let msg = intruder.stderr.to_lowercase();
    assert!(
        msg.contains("permission"),
        "refused for lack of permissions: {}",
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
