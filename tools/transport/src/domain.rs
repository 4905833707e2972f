//! Each OS user owns their iceoryx2 domain (issue 14).
//!
//! An iceoryx2 domain is a prefix (`global.prefix`, the start of every file name in `/dev/shm`)
//! and a root path (`global.root-path`, where the service and node files live). By default each
//! user has their own: prefix `fuzzloop_u<uid>_` and root `/tmp/fuzzloop-<uid>/`
//! ([`fuzzloop_protocol::services::default_iox_prefix`], PROTOCOL.md §2), so two users' loops never
//! meet.
//!
//! iceoryx2 keeps everything owner-only except one file: the domain's node counter
//! `/dev/shm/<prefix><hash>_node.<version>.global_mgmt`, which it creates with mode 0666 (its
//! `enable_global_access`). Another user who truncates it makes every node creation of the domain
//! fail or hang. So around every node fuzzloop creates ([`create_node`], the one place: the
//! daemons' loop node, their peer monitors, `run`'s telemetry recorder):
//!
//! - **before** it ([`before`]), the root directory (if it exists) must be a real directory owned
//!   by this process's effective uid and not writable by group or others, and every `global_mgmt`
//!   file of the prefix that exists must be a regular file owned by this uid and not writable by
//!   group or others: one that is is waited for up to [`CHMOD_GRACE`] (another fuzzloop process
//!   of this user may be between iceoryx2's 0666 and its own 0600), then refused;
//! - **after** it ([`after`]), the root must exist and pass the same check (and so must its
//!   `services/` and `nodes/`); a `global_mgmt` file that did not exist before is set to mode
//!   0600 (this process, or another of this user starting at the same moment, just created it).
//!
//! A refusal is [`TransportError::Domain`]: one line naming the file, its owner or mode, and
//! what to do. It comes before the node is used for anything, so the daemon exits 1 before any
//! tick. What is left: iceoryx2 makes the file 0666 a few microseconds before the creator's
//! 0600, and the names are predictable, so another user can still pre-create the file or the
//! root (then fuzzloop refuses, naming them: a denial of service with a clear message, not a
//! hang); README, "Security and limits".

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use crate::TransportError;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";
/// How long a `global_mgmt` file that existed before this process's node may stay writable by
/// group or others before fuzzloop refuses it: a fuzzloop process of the same user that created
/// it sets 0600 within microseconds of iceoryx2's 0666.
pub const CHMOD_GRACE: Duration = Duration::from_secs(1);
/// The mode fuzzloop gives a `global_mgmt` file it created.
pub const MGMT_MODE: u32 = 0o600;
/// The bits a domain's directory or file must not have: writable by group or others.
const UNSAFE_BITS: u32 = 0o022;
/// Length of the hex hash iceoryx2 puts between the prefix and `_node.`.
const HASH_LEN: usize = 40;

/// This process's effective uid, the owner of every file it creates.
pub fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// The user name of `uid`, or `None` (no passwd entry, as for a raw uid).
pub fn user_name(uid: u32) -> Option<String> {
    let mut buf = vec![0 as libc::c_char; 4096];
    // SAFETY: all-zero is a valid `passwd` (null pointers, zero ids); it is only read after
    // getpwuid_r succeeded and filled it.
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: valid pointers to a passwd, a buffer of the given length, and a result pointer.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pwd, buf.as_mut_ptr(), buf.len(), &mut result) };
    if rc != 0 || result.is_null() || pwd.pw_name.is_null() {
        return None;
    }
    // SAFETY: on success pw_name points to a NUL-terminated string inside `buf`.
    let name = unsafe { std::ffi::CStr::from_ptr(pwd.pw_name) };
    Some(name.to_string_lossy().into_owned())
}

/// `uid 1001 (alice)`, or `uid 1001` without a passwd entry.
pub fn describe_uid(uid: u32) -> String {
    match user_name(uid) {
        Some(n) => format!("uid {uid} ({n})"),
        None => format!("uid {uid}"),
    }
}

/// The prefix of `config`, as text.
pub fn prefix_of(config: &Config) -> String {
    String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned()
}

/// The root path of `config`, as a path.
pub fn root_of(config: &Config) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned())
}

/// Whether `name` (a file name in `/dev/shm`) is a `global_mgmt` file of `prefix`:
/// `<prefix><40 hex>_node.<version>.global_mgmt`. The hash pins the prefix exactly: a longer
/// prefix that starts with this one does not match.
pub fn is_global_mgmt(name: &str, prefix: &str) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    let b = rest.as_bytes();
    b.len() > HASH_LEN
        && b[..HASH_LEN].iter().all(u8::is_ascii_hexdigit)
        && b[HASH_LEN..].starts_with(b"_node.")
        && rest.ends_with(".global_mgmt")
}

/// The `global_mgmt` files of `prefix` in `/dev/shm`, sorted.
pub fn global_mgmt_files(prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(SHM_DIR)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| is_global_mgmt(&e.file_name().to_string_lossy(), prefix))
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

fn refuse(path: &Path, problem: String) -> TransportError {
    TransportError::Domain {
        path: path.display().to_string(),
        problem,
    }
}

/// The hint of a refusal: the way out.
fn way_out(what: &str) -> String {
    format!(
        "remove {what} once no loop of this domain runs, or choose a domain of your own \
         (FUZZLOOP_IOX_PREFIX, FUZZLOOP_IOX_ROOT)"
    )
}

/// Checks a directory of the domain: a real directory owned by `uid`, not writable by group
/// or others. `Ok(false)` when it does not exist.
fn check_dir(path: &Path, uid: u32) -> Result<bool, TransportError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(refuse(path, format!("cannot be read ({e})"))),
    };
    if meta.file_type().is_symlink() {
        return Err(refuse(
            path,
            format!(
                "is a symbolic link (owned by {}); fuzzloop needs a directory of its own: {}",
                describe_uid(meta.uid()),
                way_out("it")
            ),
        ));
    }
    if !meta.is_dir() {
        return Err(refuse(
            path,
            format!("is not a directory: {}", way_out("it")),
        ));
    }
    if meta.uid() != uid {
        return Err(refuse(
            path,
            format!(
                "is owned by {}, not by this process's {}: another user made it, and could \
                 replace the loop's files in it; {}",
                describe_uid(meta.uid()),
                describe_uid(uid),
                way_out("it")
            ),
        ));
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & UNSAFE_BITS != 0 {
        return Err(refuse(
            path,
            format!(
                "is writable by group or others (mode {mode:o}): another user could replace \
                 the loop's files in it; chmod go-w it, or {}",
                way_out("it")
            ),
        ));
    }
    Ok(true)
}

/// Checks a `global_mgmt` file: a regular file owned by `uid`.
fn check_mgmt_owner(path: &Path, uid: u32) -> Result<Option<u32>, TransportError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        // Removed meanwhile (a same-user cleanup): nothing to check.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(refuse(path, format!("cannot be read ({e})"))),
    };
    if !meta.file_type().is_file() {
        return Err(refuse(
            path,
            format!(
                "is not a regular file (owned by {}): {}",
                describe_uid(meta.uid()),
                way_out("it")
            ),
        ));
    }
    if meta.uid() != uid {
        return Err(refuse(
            path,
            format!(
                "is owned by {}, not by this process's {}: another user created iceoryx2's node \
                 counter of this domain and can stop every loop in it; {}",
                describe_uid(meta.uid()),
                describe_uid(uid),
                way_out("it")
            ),
        ));
    }
    Ok(Some(meta.permissions().mode() & 0o7777))
}

/// What the domain held before this process created its node.
#[derive(Debug, Clone)]
pub struct Before {
    mgmt: Vec<PathBuf>,
}

/// The checks before a node is created: the root (if it exists) and the `global_mgmt` files
/// that exist already (owned by this user, and not writable by group or others within
/// [`CHMOD_GRACE`]).
pub fn before(config: &Config) -> Result<Before, TransportError> {
    let uid = euid();
    check_dir(&root_of(config), uid)?;
    let mgmt = global_mgmt_files(&prefix_of(config));
    for m in &mgmt {
        if let Some(mode) = check_mgmt_owner(m, uid)? {
            wait_until_private(m, uid, mode)?;
        }
    }
    Ok(Before { mgmt })
}

/// The checks a launcher (`fuzzloop run`) makes before it starts any process of the domain:
/// those of [`before`]. Creates nothing.
pub fn precheck(config: &Config) -> Result<(), TransportError> {
    before(config).map(|_| ())
}

/// The checks after a node is created: the root and its `services/` and `nodes/`, and each
/// `global_mgmt` file (set to 0600 if it is new, refused if it stays writable by others).
pub fn after(config: &Config, before: &Before) -> Result<(), TransportError> {
    let uid = euid();
    let root = root_of(config);
    if !check_dir(&root, uid)? {
        return Err(refuse(
            &root,
            "does not exist after iceoryx2 created its node there".to_string(),
        ));
    }
    for sub in ["services", "nodes"] {
        check_dir(&root.join(sub), uid)?;
    }
    for m in global_mgmt_files(&prefix_of(config)) {
        let Some(mode) = check_mgmt_owner(&m, uid)? else {
            continue;
        };
        if mode & 0o077 == 0 {
            continue;
        }
        if !before.mgmt.contains(&m) {
            // New: this process (or another of this user, at the same moment) created it.
            std::fs::set_permissions(&m, std::fs::Permissions::from_mode(MGMT_MODE))
                .map_err(|e| refuse(&m, format!("cannot be set to mode {MGMT_MODE:o} ({e})")))?;
            continue;
        }
        wait_until_private(&m, uid, mode)?;
    }
    Ok(())
}

/// Waits up to [`CHMOD_GRACE`] for a `global_mgmt` file that existed before this process's
/// node to lose its group and world write bits (its creator, a fuzzloop process of this user,
/// sets 0600 right after iceoryx2's 0666); refuses it otherwise.
fn wait_until_private(path: &Path, uid: u32, mut mode: u32) -> Result<(), TransportError> {
    let start = Instant::now();
    while mode & UNSAFE_BITS != 0 {
        if start.elapsed() >= CHMOD_GRACE {
            return Err(refuse(
                path,
                format!(
                    "is writable by group or others (mode {mode:o}) and was not made by a \
                     fuzzloop process (they set {MGMT_MODE:o}): another user may hold it open \
                     and stop every loop of this domain; {}",
                    way_out("it")
                ),
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
        match check_mgmt_owner(path, uid)? {
            Some(m) => mode = m,
            None => return Ok(()),
        }
    }
    Ok(())
}

/// Creates the iceoryx2 node `name` in the domain of `config`, with the checks of [`before`]
/// and [`after`] around it; signal handling disabled (fuzzloop owns SIGINT and SIGTERM).
pub fn create_node(config: &Config, name: &str) -> Result<Node<ipc::Service>, TransportError> {
    let node_name = NodeName::new(name).map_err(|e| TransportError::Setup {
        what: format!("node name {name:?}"),
        reason: format!("{e:?}"),
    })?;
    let before = before(config)?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| TransportError::Setup {
            what: format!("iceoryx2 node {name}"),
            reason: format!(
                "{e} (in the domain of prefix {:?} and root {})",
                prefix_of(config),
                root_of(config).display()
            ),
        })?;
    after(config, &before)?;
    Ok(node)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_prefix_s_own_global_mgmt_files_match() {
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        let p = "fuzzloop_u0_";
        assert!(is_global_mgmt(
            &format!("{p}{hash}_node.0_10_0.global_mgmt"),
            p
        ));
        // A longer prefix starting with this one, another suffix, a short hash.
        assert!(!is_global_mgmt(
            &format!("{p}x{hash}_node.0_10_0.global_mgmt"),
            p
        ));
        assert!(!is_global_mgmt(&format!("{p}{hash}_1234.dynamic"), p));
        assert!(!is_global_mgmt(
            &format!("{p}abc_node.0_10_0.global_mgmt"),
            p
        ));
        assert!(!is_global_mgmt(
            &format!("iox2_{hash}_node.0_10_0.global_mgmt"),
            p
        ));
    }

    #[test]
    fn a_world_writable_or_foreign_directory_is_refused() {
        let dir = std::env::temp_dir().join(format!("fzdom-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
        assert!(check_dir(&dir, euid()).unwrap());
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o1777)).unwrap();
        let e = check_dir(&dir, euid()).unwrap_err().to_string();
        assert!(e.contains("writable by group or others (mode 1777)"), "{e}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        let e = check_dir(&dir, euid() + 1).unwrap_err().to_string();
        assert!(
            e.contains(&format!("is owned by {}", describe_uid(euid()))),
            "{e}"
        );
        assert!(!check_dir(&dir.join("absent"), euid()).unwrap());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
