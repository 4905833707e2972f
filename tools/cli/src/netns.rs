//! Two hosts on one machine (issue 12): a pair of network namespaces joined by a veth pair, for
//! the tests and for `bench --across-netns`.
//!
//! [`NetnsPair::create`] makes namespaces `<prefix><pid>-<n>a` and `…b`, moves one end of
//! a veth pair into each (interfaces named as their namespaces), addresses them
//! [`ADDR_A`]/30 and [`ADDR_B`]/30 and brings them (and each namespace's loopback) up. The two
//! sides reach each other only through those addresses. [`NetnsPair::command`] runs a program
//! inside side A or B, optionally in a time namespace of its own whose `CLOCK_MONOTONIC` is
//! offset (`unshare --time --monotonic <s> --fork`), so that the two sides' clocks really differ.
//! [`NetnsPair::set_link`] sets side A's end down or up (the link-down fault).
//!
//! Dropping the pair deletes both namespaces (the veth pair goes with them), also when a test
//! panics; [`remove_stale`] deletes namespaces left by a process of the same prefix that no
//! longer runs (a test killed before its guard dropped). Everything here needs root (the
//! `ip netns` and `unshare --time` calls): [`is_root`] says whether this process is.

use std::ffi::OsStr;
use std::process::{Command, Stdio};

/// Side A's address (the controller's host: it listens there).
pub const ADDR_A: &str = "10.201.0.1";
/// Side B's address (the plant's host: it connects to A).
pub const ADDR_B: &str = "10.201.0.2";

/// One side of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The first namespace, [`ADDR_A`].
    A,
    /// The second namespace, [`ADDR_B`].
    B,
}

/// A failed `ip` or `unshare` call: the command and what it printed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{command}: {detail}")]
pub struct NetnsError {
    /// The command line.
    pub command: String,
    /// Its stderr, or why it could not run.
    pub detail: String,
}

/// Whether this process runs as root (the namespaces need it).
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() == 0 }
}

/// Runs `ip <args>`; an exit other than 0 is an error with its stderr.
fn ip(args: &[&str]) -> Result<(), NetnsError> {
    let command = format!("ip {}", args.join(" "));
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| NetnsError {
            command: command.clone(),
            detail: format!("cannot run `ip` ({e}): install iproute2"),
        })?;
    if out.status.success() {
        Ok(())
    } else {
        Err(NetnsError {
            command,
            detail: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        })
    }
}

/// The network namespaces that exist (`ip netns list`'s first column).
pub fn list() -> Vec<String> {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else {
        return Vec::new();
    };
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

/// Deletes the namespaces `<prefix><pid>-<n>a|b` whose process `pid` no longer runs; returns
/// their names. This process's own are never stale: they are the live pairs of its other
/// threads (tests run in parallel), each deleted when its pair drops.
pub fn remove_stale(prefix: &str) -> Vec<String> {
    let mut removed = Vec::new();
    for name in list() {
        let Some(rest) = name.strip_prefix(prefix) else {
            continue;
        };
        let Some(pid) = rest
            .split_once('-')
            .and_then(|(p, _)| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == std::process::id() || std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        if ip(&["netns", "del", &name]).is_ok() {
            removed.push(name);
        }
    }
    removed
}

/// Two network namespaces joined by a veth pair; deleted on drop.
#[derive(Debug)]
pub struct NetnsPair {
    /// Side A's namespace (also its veth end's name).
    pub a: String,
    /// Side B's namespace (also its veth end's name).
    pub b: String,
}

impl NetnsPair {
    /// Makes the pair `<prefix><pid>-<n>a`, `<prefix><pid>-<n>b` (`n` counts this process's
    /// pairs), stale ones of `prefix` removed first. `prefix` is short (at most 3 bytes): an
    /// interface name has at most 15.
    pub fn create(prefix: &str) -> Result<NetnsPair, NetnsError> {
        static COUNT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        remove_stale(prefix);
        let pid = std::process::id();
        let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 100;
        let pair = NetnsPair {
            a: format!("{prefix}{pid}-{n}a"),
            b: format!("{prefix}{pid}-{n}b"),
        };
        for name in [&pair.a, &pair.b] {
            if list().contains(name) {
                ip(&["netns", "del", name])?;
            }
        }
        // From here on, a failure drops `pair`, which deletes what was made.
        let (a, b) = (pair.a.as_str(), pair.b.as_str());
        ip(&["netns", "add", a])?;
        ip(&["netns", "add", b])?;
        ip(&["link", "add", a, "type", "veth", "peer", "name", b])?;
        ip(&["link", "set", a, "netns", a])?;
        ip(&["link", "set", b, "netns", b])?;
        ip(&["-n", a, "addr", "add", &format!("{ADDR_A}/30"), "dev", a])?;
        ip(&["-n", b, "addr", "add", &format!("{ADDR_B}/30"), "dev", b])?;
        for (ns, dev) in [(a, a), (b, b), (a, "lo"), (b, "lo")] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
        }
        Ok(pair)
    }

    /// The namespace of `side`.
    pub fn ns(&self, side: Side) -> &str {
        match side {
            Side::A => &self.a,
            Side::B => &self.b,
        }
    }

    /// The address of `side`.
    pub fn addr(side: Side) -> &'static str {
        match side {
            Side::A => ADDR_A,
            Side::B => ADDR_B,
        }
    }

    /// A command that runs `program` inside `side`'s namespace (`ip netns exec`), and with
    /// `monotonic_offset_s` in a new time namespace whose `CLOCK_MONOTONIC` is that many seconds
    /// ahead (`unshare --time --monotonic <s> --fork --kill-child`: the program is unshare's
    /// child, killed with SIGKILL if unshare is; unshare exits with its status). Add the
    /// program's arguments with [`Command::arg`].
    pub fn command(
        &self,
        side: Side,
        monotonic_offset_s: Option<i64>,
        program: impl AsRef<OsStr>,
    ) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", self.ns(side)]);
        if let Some(s) = monotonic_offset_s {
            c.args(["unshare", "--time", "--monotonic", &s.to_string()])
                .args(["--fork", "--kill-child"]);
        }
        c.arg(program);
        c
    }

    /// Sets `side`'s veth end down (`up = false`) or up.
    pub fn set_link(&self, side: Side, up: bool) -> Result<(), NetnsError> {
        let ns = self.ns(side);
        ip(&["-n", ns, "link", "set", ns, if up { "up" } else { "down" }])
    }
}

impl Drop for NetnsPair {
    fn drop(&mut self) {
        for n in [&self.a, &self.b] {
            let _ = ip(&["netns", "del", n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_enters_the_namespace_and_then_the_time_namespace() {
        let pair = NetnsPair {
            a: "fzu0a".into(),
            b: "fzu0b".into(),
        };
        let c = pair.command(Side::B, Some(1000), "plant-daemon");
        let args: Vec<_> = c
            .get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(c.get_program(), "ip");
        assert_eq!(
            args,
            [
                "netns",
                "exec",
                "fzu0b",
                "unshare",
                "--time",
                "--monotonic",
                "1000",
                "--fork",
                "--kill-child",
                "plant-daemon"
            ]
        );
        let c = pair.command(Side::A, None, "controller-daemon");
        let args: Vec<_> = c
            .get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(args, ["netns", "exec", "fzu0a", "controller-daemon"]);
        // Not made by create: nothing to delete, and dropping it must not fail.
        std::mem::forget(pair);
    }

    #[test]
    fn a_pair_made_as_root_reaches_across_and_is_gone_after_drop() {
        if !is_root() {
            eprintln!("skipped: not root (network namespaces need it)");
            return;
        }
        let pair = NetnsPair::create("fzu").expect("create the pair");
        // A second pair of this process (another test's, in parallel) leaves the first alone.
        let second = NetnsPair::create("fzu").expect("create a second pair");
        let names = list();
        for n in [&pair.a, &pair.b, &second.a, &second.b] {
            assert!(names.contains(n), "{n} in {names:?}");
        }
        drop(second);
        // Side B sees A's address through the veth, and its clock is offset.
        let out = pair
            .command(Side::B, Some(1000), "cat")
            .arg("/proc/self/timens_offsets")
            .output()
            .expect("run cat in B");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("monotonic") && text.contains("1000"),
            "{text}"
        );
        let route = Command::new("ip")
            .args(["-n", &pair.b, "route", "get", ADDR_A])
            .output()
            .expect("ip route get");
        assert!(route.status.success(), "{route:?}");
        assert!(
            String::from_utf8_lossy(&route.stdout).contains(&pair.b),
            "{route:?}"
        );
        pair.set_link(Side::A, false).expect("link down");
        pair.set_link(Side::A, true).expect("link up");
        let (a, b) = (pair.a.clone(), pair.b.clone());
        drop(pair);
        let names = list();
        assert!(!names.contains(&a) && !names.contains(&b), "{names:?}");
    }
}
