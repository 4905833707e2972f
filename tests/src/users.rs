//! A second OS user for the tests that need one (issue 14), and the name of an iceoryx2
//! domain's `global_mgmt` node counter.
//!
//! [`OtherUser::create`] makes a user with a unique name as root (`useradd`, no home, no login
//! shell) and dropping it removes the user (`userdel`), also when the test fails. Its commands
//! run with the user's uid and gid and no supplementary groups.

use std::os::unix::process::CommandExt;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use fuzzloop_transport::domain;
use fuzzloop_transport::iox::Iceoryx2Options;

/// A temporary OS user, removed when dropped.
#[derive(Debug)]
pub struct OtherUser {
    /// The user name.
    pub name: String,
    /// Its uid.
    pub uid: u32,
    /// Its primary gid.
    pub gid: u32,
}

/// The effective uid of this process.
pub fn euid() -> u32 {
    domain::euid()
}

fn id(flag: &str, name: &str) -> u32 {
    let out = Command::new("id")
        .args([flag, name])
        .output()
        .expect("run id");
    assert!(out.status.success(), "id {flag} {name}: {out:?}");
    String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .unwrap_or_else(|e| panic!("id {flag} {name}: {e}"))
}

impl OtherUser {
    /// Creates user `fzl<pid><tag>` (at most 32 bytes). Needs root: these tests run as root in
    /// CI and on the developers' machines.
    pub fn create(tag: &str) -> Self {
        assert_eq!(
            euid(),
            0,
            "this test creates a second OS user and must run as root"
        );
        let mut name = format!("fzl{}{tag}", std::process::id());
        name.truncate(32);
        // useradd takes a lock on /etc/passwd: another test creating a user at the same moment
        // makes it fail with exit 10; try again a few times.
        let mut last = None;
        for _ in 0..50 {
            let out = Command::new("useradd")
                .args(["-M", "-N", "-s", "/usr/sbin/nologin", &name])
                .output()
                .expect("run useradd");
            if out.status.success() {
                last = None;
                break;
            }
            last = Some(out);
            std::thread::sleep(Duration::from_millis(100));
        }
        if let Some(out) = last {
            panic!("useradd {name}: {out:?}");
        }
        OtherUser {
            uid: id("-u", &name),
            gid: id("-g", &name),
            name,
        }
    }

    /// `program` as this user (uid, gid, no supplementary groups: std drops them when root
    /// sets a uid), with piped output.
    pub fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.uid(self.uid)
            .gid(self.gid)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// Runs `sh -c script` as this user and waits for it.
    pub fn sh(&self, script: &str) -> Output {
        self.command("sh")
            .args(["-c", script])
            .output()
            .expect("run sh as the other user")
    }
}

impl Drop for OtherUser {
    fn drop(&mut self) {
        for _ in 0..50 {
            match Command::new("userdel").arg(&self.name).output() {
                Ok(o) if o.status.success() => return,
                _ => std::thread::sleep(Duration::from_millis(100)),
            }
        }
        eprintln!("warning: could not remove the test user {}", self.name);
    }
}

/// The file name of the `global_mgmt` node counter iceoryx2 makes in `/dev/shm` for `prefix`,
/// found as iceoryx2 makes it: a node is created in a throwaway domain, its counter's name read
/// back, and the throwaway files removed.
pub fn global_mgmt_name(prefix: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tag = format!("fzgm{}_{n}_", std::process::id());
    let root = std::env::temp_dir().join(format!("fzgm-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let opts = Iceoryx2Options {
        prefix: Some(tag.clone()),
        root: Some(format!("{}/", root.display())),
        ..Iceoryx2Options::new("probe")
    };
    let node = opts
        .create_node("fuzzloop-test-probe")
        .unwrap_or_else(|e| panic!("probe node: {e}"));
    drop(node);
    let files = domain::global_mgmt_files(&tag);
    let _ = std::fs::remove_dir_all(&root);
    for f in &files {
        let _ = std::fs::remove_file(f);
    }
    assert_eq!(files.len(), 1, "one node counter: {files:?}");
    let name = files[0]
        .file_name()
        .expect("a file name")
        .to_string_lossy()
        .into_owned();
    format!("{prefix}{}", &name[tag.len()..])
}
