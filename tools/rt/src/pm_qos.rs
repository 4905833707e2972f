//! Linux PM QoS: a CPU wake-up latency request held on `/dev/cpu_dma_latency` for as long as
//! the loop runs (`loop.pm_qos_us`, default 0).
//!
//! A vCPU with nothing to run halts (this project's VMs use the `haltpoll` cpuidle driver), and a
//! halted vCPU comes back late: up to tens of milliseconds here, against ~1.5 ms for the longest
//! gap a spinning thread sees. A loop that sleeps between ticks pays that on every wake-up. Writing
//! a latency bound to `/dev/cpu_dma_latency` and keeping the file open asks the kernel to keep
//! every CPU in idle states that wake up within the bound; with 0 the idle loop polls instead of
//! halting. cyclictest does the same by default.
//!
//! What it does to the machine: while a loop runs, the idle cores poll instead of halting, so they
//! burn power (on a VM: host CPU time) instead of sleeping. The loop's own CPU figures do not
//! change (the polling is the idle task's, not the daemon's).
//!
//! The request is the process's open file: the kernel drops it when the file closes, which happens
//! when [`PmQosRequest`] is dropped and also when the process dies in any way, SIGKILL included.
//! The file is root's (mode 0600) on most systems: a refusal is reported, never fatal.
//!
//! ```
//! use fuzzloop_rt::pm_qos::{PmQos, PmQosRequest};
//!
//! let held = PmQosRequest::hold(PmQos::Us(0));
//! match &held {
//!     Ok(Some(r)) => assert_eq!(r.value_us(), 0),
//!     Ok(None) => unreachable!("only `off` asks for nothing"),
//!     Err(refusal) => assert!(refusal.starts_with("PM QoS 0 µs refused: ")),
//! }
//! drop(held); // the request ends with the file
//! assert!(matches!(PmQosRequest::hold(PmQos::Off), Ok(None)));
//! ```

use std::fs::File;
use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// The device file of the CPU latency request.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// The largest request the kernel takes (a signed 32-bit number of µs).
pub const MAX_US: i64 = i32::MAX as i64;

/// `loop.pm_qos_us`: a CPU wake-up latency bound in µs, or `off` (no request).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PmQos {
    /// No request: the cores halt when idle (the kernel's default).
    Off,
    /// Hold this bound, in µs, while the loop runs. Range-checked by
    /// [`crate::config::LoopConfig::validate`] (0 ..= [`MAX_US`]).
    Us(i64),
}

impl Default for PmQos {
    /// 0 µs: the idle cores poll while the loop runs.
    fn default() -> Self {
        PmQos::Us(0)
    }
}

impl PmQos {
    /// The bound asked for, in µs (`None` for `off`).
    pub fn requested_us(self) -> Option<i64> {
        match self {
            PmQos::Off => None,
            PmQos::Us(v) => Some(v),
        }
    }

    /// Checks the range; the error is the message of `loop.pm_qos_us`'s [`ConfigError`].
    ///
    /// [`ConfigError`]: crate::config::ConfigError
    pub fn check(self) -> Result<(), String> {
        match self.requested_us() {
            Some(v) if !(0..=MAX_US).contains(&v) => Err(format!(
                "must be a whole number of µs in 0..={MAX_US}, or \"off\", got {v}"
            )),
            _ => Ok(()),
        }
    }
}

impl std::fmt::Display for PmQos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.requested_us() {
            None => f.write_str("off"),
            Some(v) => write!(f, "{v} µs"),
        }
    }
}

impl Serialize for PmQos {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.requested_us() {
            None => s.serialize_str("off"),
            Some(v) => s.serialize_i64(v),
        }
    }
}

impl<'de> Deserialize<'de> for PmQos {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = PmQos;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a whole number of µs (0 = idle cores poll) or the string \"off\"")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<PmQos, E> {
                Ok(PmQos::Us(v))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<PmQos, E> {
                Ok(PmQos::Us(i64::try_from(v).unwrap_or(i64::MAX)))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<PmQos, E> {
                if v == "off" {
                    Ok(PmQos::Off)
                } else {
                    Err(E::custom(format!(
                        "expected a whole number of µs or \"off\", got \"{v}\""
                    )))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A held request: the open `/dev/cpu_dma_latency`. Dropping it ends the request.
#[derive(Debug)]
pub struct PmQosRequest {
    _file: File,
    value_us: i32,
}

impl PmQosRequest {
    /// Opens [`DEVICE`] and writes `setting`'s bound (a binary s32, as the kernel reads it).
    /// `Ok(None)` for `off`; `Err` is the refusal, one line saying what and why.
    pub fn hold(setting: PmQos) -> Result<Option<Self>, String> {
        Self::hold_on(Path::new(DEVICE), setting)
    }

    /// [`hold`](Self::hold) on another file (tests).
    pub fn hold_on(path: &Path, setting: PmQos) -> Result<Option<Self>, String> {
        let Some(v) = setting.requested_us() else {
            return Ok(None);
        };
        let refused = |why: String| format!("PM QoS {v} µs refused: {}: {why}", path.display());
        let value_us = i32::try_from(v).map_err(|_| refused("out of range".into()))?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| {
                refused(match e.raw_os_error() {
                    Some(libc::EACCES) | Some(libc::EPERM) => {
                        format!("{e} (the file is root's; run as root or grant write access)")
                    }
                    Some(libc::ENOENT) => format!("{e} (a kernel without CPU latency QoS)"),
                    _ => e.to_string(),
                })
            })?;
        file.write_all(&value_us.to_ne_bytes())
            .map_err(|e| refused(e.to_string()))?;
        Ok(Some(PmQosRequest {
            _file: file,
            value_us,
        }))
    }

    /// The bound held, in µs.
    pub fn value_us(&self) -> i32 {
        self.value_us
    }
}

/// The machine's current CPU latency bound, as the kernel aggregates every request (the
/// smallest; 2 000 000 000 µs with none), read from [`DEVICE`]. `None` if it cannot be read.
pub fn current_us() -> Option<i32> {
    let bytes = std::fs::read(DEVICE).ok()?;
    Some(i32::from_ne_bytes(bytes.get(..4)?.try_into().ok()?))
}

/// Whether process `pid` holds [`DEVICE`] open (one of its `/proc/<pid>/fd` links points to it).
pub fn held_by(pid: u32) -> bool {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| {
            d.flatten()
                .any(|e| std::fs::read_link(e.path()).is_ok_and(|t| t == Path::new(DEVICE)))
        })
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct T {
        v: PmQos,
    }

    fn parse(text: &str) -> Result<PmQos, String> {
        toml::from_str::<T>(text)
            .map(|t| t.v)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn the_setting_parses_from_a_number_or_off() {
        assert_eq!(parse("v = 0").unwrap().requested_us(), Some(0));
        assert_eq!(parse("v = 20").unwrap().requested_us(), Some(20));
        assert_eq!(parse("v = \"off\"").unwrap(), PmQos::Off);
        assert_eq!(PmQos::default().requested_us(), Some(0));
        for bad in ["v = \"on\"", "v = 1.5", "v = true"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains("µs") || e.contains("off"), "{bad}: {e}");
        }
        assert!(parse("v = -1").unwrap().check().is_err());
        assert!(PmQos::Us(MAX_US + 1).check().is_err());
        assert!(PmQos::Us(MAX_US).check().is_ok());
        assert_eq!(PmQos::Off.to_string(), "off");
        assert_eq!(PmQos::default().to_string(), "0 µs");
    }

    #[test]
    fn a_request_is_held_while_the_file_is_open_and_released_after() {
        let me = std::process::id();
        match PmQosRequest::hold(PmQos::Us(0)) {
            Ok(Some(r)) => {
                assert!(held_by(me));
                // The kernel's bound is the smallest request: ours, 0.
                assert_eq!(current_us(), Some(0));
                drop(r);
                assert!(!held_by(me), "released with the file");
            }
            Ok(None) => panic!("0 asks for a request"),
            Err(refusal) => {
                assert!(refusal.starts_with("PM QoS 0 µs refused: "), "{refusal}");
                assert!(!held_by(me));
            }
        }
        let e = PmQosRequest::hold_on(Path::new("/nonexistent/cpu_dma_latency"), PmQos::Us(0))
            .unwrap_err();
        assert!(e.contains("/nonexistent/cpu_dma_latency"), "{e}");
    }
}
