//! CPU pinning, SCHED_FIFO and mlockall, and the `rt` object of the report. [`enter_loop_thread`]
//! does all of a loop thread's set-up, with the timer slack and the PM QoS request
//! ([`crate::pm_qos`]) too.
//!
//! Call these once, before the loop, from the thread that will run it:
//!
//! 1. [`pin_to_core`] pins the calling thread to one core (core_affinity, i.e. `sched_setaffinity`).
//!    The plant and the controller each spin on a core of their own; a core that does not exist is
//!    an error that names the cores that do.
//! 2. [`apply_rt`] asks, opt-in, for `SCHED_FIFO` at a priority (calling thread) and for
//!    `mlockall(MCL_CURRENT | MCL_FUTURE)` (whole process). A refusal is never an error: the loop
//!    runs without the setting, and [`RtGranted::refused`] says what was refused and why, e.g.
//!    `SCHED_FIFO 80 refused: EPERM (needs CAP_SYS_NICE or an rtprio limit)`.
//! 3. Allocate the histograms after `mlockall`, so that `MCL_FUTURE` locks (and pre-faults) them
//!    too.
//!
//! # RT throttling
//!
//! The kernel lets real-time tasks use only `sched_rt_runtime_us` of every `sched_rt_period_us`
//! (default 950 000 of 1 000 000: 95 %); past that, every RT task on the CPU is stopped until the
//! period ends. A loop that *spins* at FIFO priority uses its core without pause and hits the
//! throttle: for 50 ms of every second it does not run at all, which shows up as a burst of late
//! ticks once a second. The spin window therefore has to leave the thread sleeping for more than
//! 5 % of each period. [`apply_rt`] reads both values and, when FIFO was granted and the throttle is
//! active, adds a note saying so to [`RtGranted::notes`]; with the throttle off
//! (`sched_rt_runtime_us = -1`) it notes that a spinning FIFO task can starve its core instead.

use crate::error::RtError;
use crate::pm_qos::{PmQos, PmQosRequest};
use serde::{Deserialize, Serialize};

/// The cores that exist and are online (`/sys/devices/system/cpu/online`), or, if that cannot be
/// read, the cores the calling thread may run on. Sorted.
pub fn available_cores() -> Vec<usize> {
    if let Some(cores) = std::fs::read_to_string("/sys/devices/system/cpu/online")
        .ok()
        .and_then(|s| parse_cpu_list(&s))
    {
        return cores;
    }
    let mut cores: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    cores.sort_unstable();
    cores
}

/// Parses the kernel's CPU list format (`0-3,8,10-11`). `None` for anything else.
pub fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let text = text.trim();
    if text.is_empty() {
        return None;
    }
    let mut cores = Vec::new();
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                if a > b || b - a > 65_536 {
                    return None;
                }
                cores.extend(a..=b);
            }
            None => cores.push(part.trim().parse().ok()?),
        }
    }
    cores.sort_unstable();
    cores.dedup();
    Some(cores)
}

/// Pins the calling thread to `core`. A core that does not exist is refused with the list of
/// those that do; a core the kernel will not let this thread use (a cpuset) is
/// [`RtError::PinFailed`] with the OS error.
pub fn pin_to_core(core: usize) -> Result<(), RtError> {
    let available = available_cores();
    if !available.contains(&core) {
        return Err(RtError::NoSuchCore { core, available });
    }
    if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
        Ok(())
    } else {
        let os = std::io::Error::last_os_error();
        let allowed: Vec<usize> = core_affinity::get_core_ids()
            .unwrap_or_default()
            .into_iter()
            .map(|c| c.id)
            .collect();
        Err(RtError::PinFailed {
            core,
            reason: format!("{os} (this thread may run on {allowed:?})"),
        })
    }
}

/// What [`apply_rt`] got. Only what was both asked for and granted is set.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtGranted {
    /// The SCHED_FIFO priority the calling thread now runs at, if it was asked for and granted.
    pub fifo_priority: Option<i32>,
    /// Whether the process's memory is now locked.
    pub mlockall: bool,
    /// One line per refused setting, saying what was refused and why.
    pub refused: Vec<String>,
    /// Advice about what was granted (the RT throttle and the spin window).
    pub notes: Vec<String>,
}

/// The name of an errno value as the man pages write it, with what it usually means here.
fn errno_name(errno: i32) -> String {
    match errno {
        libc::EPERM => "EPERM".into(),
        libc::EINVAL => "EINVAL".into(),
        libc::ESRCH => "ESRCH".into(),
        libc::ENOMEM => "ENOMEM".into(),
        libc::EAGAIN => "EAGAIN".into(),
        e => format!("errno {e} ({})", std::io::Error::from_raw_os_error(e)),
    }
}

/// The refusal text for `sched_setscheduler(SCHED_FIFO, priority)` failing with `errno`.
pub fn fifo_refusal(priority: i32, errno: i32) -> String {
    let why = match errno {
        libc::EPERM => {
            " (needs CAP_SYS_NICE or an rtprio limit: `ulimit -r`, limits.conf `rtprio`)"
        }
        libc::EINVAL => " (the priority is not valid for SCHED_FIFO)",
        _ => "",
    };
    format!("SCHED_FIFO {priority} refused: {}{why}", errno_name(errno))
}

/// The refusal text for `mlockall(MCL_CURRENT | MCL_FUTURE)` failing with `errno`.
pub fn mlockall_refusal(errno: i32) -> String {
    let why = match errno {
        libc::ENOMEM | libc::EAGAIN => {
            " (RLIMIT_MEMLOCK is too small: needs CAP_IPC_LOCK or `ulimit -l unlimited`)"
        }
        libc::EPERM => " (needs CAP_IPC_LOCK)",
        _ => "",
    };
    format!("mlockall refused: {}{why}", errno_name(errno))
}

/// The kernel's RT throttle settings (`/proc/sys/kernel/sched_rt_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtThrottle {
    /// `sched_rt_runtime_us`: how long RT tasks may run per period; -1 = unlimited.
    pub runtime_us: i64,
    /// `sched_rt_period_us`: the throttle's period.
    pub period_us: i64,
}

impl RtThrottle {
    /// Reads the two values from /proc; `None` where they cannot be read (not Linux, no /proc).
    pub fn read() -> Option<Self> {
        let read = |name: &str| -> Option<i64> {
            std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
                .ok()?
                .trim()
                .parse()
                .ok()
        };
        Some(RtThrottle {
            runtime_us: read("sched_rt_runtime_us")?,
            period_us: read("sched_rt_period_us")?,
        })
    }

    /// Whether RT tasks are throttled: 0 ≤ runtime < period.
    pub fn is_active(&self) -> bool {
        self.runtime_us >= 0 && self.runtime_us < self.period_us
    }

    /// The note [`apply_rt`] adds when FIFO was granted: the throttle is active, or it is off.
    /// `None` when runtime = period (no throttling, but no unlimited runtime either: nothing to say).
    pub fn note(&self) -> Option<String> {
        if self.is_active() {
            let pct = 100.0 * self.runtime_us as f64 / self.period_us as f64;
            Some(format!(
                "RT throttling is active (sched_rt_runtime_us = {} of sched_rt_period_us = {}): a task \
                 spinning at SCHED_FIFO priority is stopped after {pct:.0} % of each period; \
                 the spin window must leave the loop sleep time every tick",
                self.runtime_us, self.period_us
            ))
        } else if self.runtime_us < 0 {
            Some(
                "RT throttling is off (sched_rt_runtime_us = -1): a task spinning at SCHED_FIFO \
                 priority can starve everything else on its core"
                    .to_string(),
            )
        } else {
            None
        }
    }
}

/// Asks for SCHED_FIFO at `fifo_priority` for the calling thread (if `Some`) and for
/// `mlockall(MCL_CURRENT | MCL_FUTURE)` (if `mlockall`). Never fails: what the kernel refuses is
/// described in [`RtGranted::refused`] and the loop goes on without it.
pub fn apply_rt(fifo_priority: Option<i32>, mlockall: bool) -> RtGranted {
    let mut granted = RtGranted::default();
    if let Some(priority) = fifo_priority {
        // SAFETY: plain queries without pointers.
        let (min, max) = unsafe {
            (
                libc::sched_get_priority_min(libc::SCHED_FIFO),
                libc::sched_get_priority_max(libc::SCHED_FIFO),
            )
        };
        if priority < min || priority > max {
            granted.refused.push(format!(
                "SCHED_FIFO {priority} refused: the priority must be {min}..={max}"
            ));
        } else {
            let param = libc::sched_param {
                sched_priority: priority,
            };
            // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            if rc == 0 {
                granted.fifo_priority = Some(priority);
                if let Some(note) = RtThrottle::read().and_then(|t| t.note()) {
                    granted.notes.push(note);
                }
            } else {
                let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
                granted.refused.push(fifo_refusal(priority, errno));
            }
        }
    }
    if mlockall {
        // SAFETY: no pointers; the flags are valid.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            granted.mlockall = true;
        } else {
            let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
            granted.refused.push(mlockall_refusal(errno));
        }
    }
    granted
}

/// The `rt` object of `report.json`: the cores and the RT settings that were granted.
///
/// `notes` is an addition to `contract.md`'s shape, written only when it is not empty.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtReport {
    /// The cores the daemons were pinned to (plant first, then controller).
    pub cores: Vec<usize>,
    /// The SCHED_FIFO priority every daemon got, or `null`.
    pub fifo_priority: Option<i32>,
    /// Whether every daemon's memory was locked.
    pub mlockall: bool,
    /// What was refused, one line per refusal.
    pub refused: Vec<String>,
    /// Advice about the granted settings (RT throttling).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// Addition: the PM QoS bound asked for (`loop.pm_qos_us`), in µs; `null` for `off`.
    #[serde(default)]
    pub pm_qos_us: Option<i64>,
    /// Addition: whether every daemon held that request on `/dev/cpu_dma_latency` for its whole
    /// loop (a refusal is in `refused`).
    #[serde(default)]
    pub pm_qos_held: bool,
    /// Addition: the loop threads' timer slack, ns (the larger of the two daemons'; 0 where
    /// unknown).
    #[serde(default)]
    pub timer_slack_ns: u64,
}

impl RtReport {
    /// The report of one daemon, pinned to `cores`, with what [`apply_rt`] granted.
    pub fn new(cores: Vec<usize>, granted: &RtGranted) -> Self {
        RtReport {
            cores,
            fifo_priority: granted.fifo_priority,
            mlockall: granted.mlockall,
            refused: granted.refused.clone(),
            notes: granted.notes.clone(),
            ..Default::default()
        }
    }

    /// Prefixes every refusal and note with `who: ` (`plant: SCHED_FIFO 80 refused: ...`), so that
    /// a merged report says which daemon it was.
    pub fn labelled(mut self, who: &str) -> Self {
        for line in self.refused.iter_mut().chain(self.notes.iter_mut()) {
            *line = format!("{who}: {line}");
        }
        self
    }

    /// The report of two daemons together: the cores of both (in order, each once); the FIFO
    /// priority only if both got one (the lower of the two if they differ); mlockall only if both
    /// got it; every refusal; every distinct note.
    pub fn merge(&self, other: &RtReport) -> RtReport {
        let mut cores = self.cores.clone();
        for c in &other.cores {
            if !cores.contains(c) {
                cores.push(*c);
            }
        }
        let fifo_priority = match (self.fifo_priority, other.fifo_priority) {
            (Some(a), Some(b)) => Some(a.min(b)),
            _ => None,
        };
        let mut notes = self.notes.clone();
        for n in &other.notes {
            if !notes.contains(n) {
                notes.push(n.clone());
            }
        }
        RtReport {
            cores,
            fifo_priority,
            mlockall: self.mlockall && other.mlockall,
            refused: self.refused.iter().chain(&other.refused).cloned().collect(),
            notes,
            pm_qos_us: self.pm_qos_us.or(other.pm_qos_us),
            pm_qos_held: self.pm_qos_held && other.pm_qos_held,
            timer_slack_ns: self.timer_slack_ns.max(other.timer_slack_ns),
        }
    }
}

/// What a loop thread asks for beyond its core: `[loop]`'s RT settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtAsk {
    /// `loop.fifo_priority`.
    pub fifo_priority: Option<i32>,
    /// `loop.mlockall`.
    pub mlockall: bool,
    /// `loop.pm_qos_us`.
    pub pm_qos: PmQos,
    /// `loop.timer_slack`, ns.
    pub timer_slack_ns: u64,
}

impl RtAsk {
    /// The settings of `[loop]`.
    pub fn of(lp: &crate::config::LoopConfig) -> Self {
        RtAsk {
            fifo_priority: lp.fifo_priority,
            mlockall: lp.mlockall,
            pm_qos: lp.pm_qos_us,
            timer_slack_ns: crate::clock::duration_ns(lp.timer_slack),
        }
    }
}

impl Default for RtAsk {
    /// Nothing opt-in: no FIFO, no mlockall, no PM QoS, a 1 ns slack.
    fn default() -> Self {
        RtAsk {
            fifo_priority: None,
            mlockall: false,
            pm_qos: PmQos::Off,
            timer_slack_ns: 1,
        }
    }
}

/// A loop thread set up by [`enter_loop_thread`]: its report and the PM QoS request, held until
/// this is dropped (keep it until the loop has ended).
#[derive(Debug)]
pub struct LoopThread {
    /// The `rt` object of the daemon's summary.
    pub rt: RtReport,
    /// The request on `/dev/cpu_dma_latency`, if asked for and granted.
    pub pm_qos: Option<PmQosRequest>,
}

/// Sets up the calling thread to run a daemon's loop, as both daemons do, in this order: pinned
/// to `core` ([`pin_to_core`]), the opt-in `SCHED_FIFO` priority and `mlockall` ([`apply_rt`]),
/// the timer slack (default 1 ns: the kernel's 50 µs would eat the spin window, see
/// [`crate::process::set_timer_slack_ns`]), and the PM QoS request ([`crate::pm_qos`], default
/// 0 µs). Only a core that does not exist is an error (it names `core_field`, the config field
/// that chose it); anything the kernel refuses is in the report's `refused` and the loop runs
/// without it.
pub fn enter_loop_thread(
    core: usize,
    core_field: &str,
    ask: &RtAsk,
) -> Result<LoopThread, crate::config::ConfigError> {
    let mut refused_pin = None;
    match pin_to_core(core) {
        Ok(()) => {}
        Err(RtError::NoSuchCore { core, available }) => {
            return Err(crate::config::ConfigError::invalid(
                core_field,
                format!("core {core} does not exist; the available cores are {available:?}"),
            ));
        }
        Err(e) => refused_pin = Some(e.to_string()),
    }
    let granted = apply_rt(ask.fifo_priority, ask.mlockall);
    let mut rt = RtReport::new(vec![core], &granted);
    rt.refused.extend(refused_pin);
    match crate::process::set_timer_slack_ns(ask.timer_slack_ns) {
        Ok(()) => rt.timer_slack_ns = ask.timer_slack_ns.max(1),
        Err(e) => rt.refused.push(e),
    }
    rt.pm_qos_us = ask.pm_qos.requested_us();
    let pm_qos = match PmQosRequest::hold(ask.pm_qos) {
        Ok(r) => r,
        Err(refusal) => {
            rt.refused.push(refusal);
            None
        }
    };
    rt.pm_qos_held = pm_qos.is_some();
    Ok(LoopThread { rt, pm_qos })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_thread_on_a_core_that_does_not_exist_is_a_config_error_naming_the_field() {
        let e = enter_loop_thread(usize::MAX, "loop.plant_core", &RtAsk::default()).unwrap_err();
        assert_eq!(e.field(), Some("loop.plant_core"));
        assert!(e.to_string().contains("does not exist"), "{e}");
    }

    #[test]
    fn cpu_lists_parse() {
        assert_eq!(parse_cpu_list("0-1\n"), Some(vec![0, 1]));
        assert_eq!(parse_cpu_list("0,2-4,7"), Some(vec![0, 2, 3, 4, 7]));
        assert_eq!(parse_cpu_list("3"), Some(vec![3]));
        for bad in ["", "a", "1-", "4-2", "0,,1", "0-99999999"] {
            assert_eq!(parse_cpu_list(bad), None, "{bad:?}");
        }
        assert!(!available_cores().is_empty());
    }

    #[test]
    fn a_core_that_does_not_exist_is_refused_naming_the_others() {
        let available = available_cores();
        let missing = available.last().unwrap() + 1_000;
        let err = pin_to_core(missing).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, RtError::NoSuchCore { core, .. } if core == missing));
        assert!(msg.contains(&format!("{available:?}")), "{msg}");
    }

    #[test]
    fn pinning_restricts_the_thread_to_that_core() {
        // In a thread of its own, so the other tests' threads keep their affinity.
        let core = *available_cores().last().unwrap();
        let mask = std::thread::spawn(move || {
            pin_to_core(core).map(|()| core_affinity::get_core_ids().unwrap_or_default())
        })
        .join()
        .unwrap()
        .unwrap();
        assert_eq!(mask, vec![core_affinity::CoreId { id: core }]);
    }

    #[test]
    fn nothing_asked_nothing_granted() {
        assert_eq!(apply_rt(None, false), RtGranted::default());
    }

    #[test]
    fn an_invalid_priority_is_refused_not_an_error() {
        for p in [0, 100, -5] {
            let g = apply_rt(Some(p), false);
            assert_eq!(g.fifo_priority, None);
            assert_eq!(g.refused.len(), 1);
            assert!(
                g.refused[0].starts_with(&format!(
                    "SCHED_FIFO {p} refused: the priority must be 1..=99"
                )),
                "{:?}",
                g.refused
            );
        }
    }

    #[test]
    fn fifo_is_granted_or_its_refusal_is_explained() {
        // In a thread of its own: the policy is per thread and dies with it.
        let (granted, policy, prio) = std::thread::spawn(|| {
            let g = apply_rt(Some(1), false);
            let mut param = libc::sched_param { sched_priority: -1 };
            // SAFETY: valid out-pointer; pid 0 is this thread.
            let policy = unsafe { libc::sched_getscheduler(0) };
            unsafe { libc::sched_getparam(0, &mut param) };
            (g, policy, param.sched_priority)
        })
        .join()
        .unwrap();
        match granted.fifo_priority {
            Some(1) => {
                assert_eq!((policy, prio), (libc::SCHED_FIFO, 1));
                assert!(granted.refused.is_empty());
                let throttle = RtThrottle::read();
                assert_eq!(
                    granted
                        .notes
                        .iter()
                        .any(|n| n.contains("throttling is active")),
                    throttle.is_some_and(|t| t.is_active()),
                    "{granted:?}"
                );
            }
            None => {
                assert_ne!(policy, libc::SCHED_FIFO);
                assert_eq!(granted.refused.len(), 1);
                assert!(
                    granted.refused[0].starts_with("SCHED_FIFO 1 refused: "),
                    "{granted:?}"
                );
            }
            other => panic!("granted a priority that was not asked for: {other:?}"),
        }
    }

    #[test]
    fn mlockall_is_granted_or_its_refusal_is_explained() {
        let g = apply_rt(None, true);
        if g.mlockall {
            let status = std::fs::read_to_string("/proc/self/status").unwrap();
            let locked_kib: u64 = status
                .lines()
                .find_map(|l| l.strip_prefix("VmLck:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
                .unwrap();
            // SAFETY: no arguments; undoes the lock for the rest of the test process.
            unsafe { libc::munlockall() };
            assert!(locked_kib > 0);
            assert!(g.refused.is_empty());
        } else {
            assert_eq!(g.refused.len(), 1);
            assert!(g.refused[0].starts_with("mlockall refused: "), "{g:?}");
        }
    }

    #[test]
    fn refusals_name_the_errno_and_the_fix() {
        assert_eq!(
            fifo_refusal(80, libc::EPERM),
            "SCHED_FIFO 80 refused: EPERM (needs CAP_SYS_NICE or an rtprio limit: `ulimit -r`, limits.conf `rtprio`)"
        );
        assert!(mlockall_refusal(libc::ENOMEM).contains("RLIMIT_MEMLOCK"));
        assert!(mlockall_refusal(libc::EPERM).contains("CAP_IPC_LOCK"));
        assert!(fifo_refusal(80, libc::EBUSY).starts_with("SCHED_FIFO 80 refused: errno "));
    }

    #[test]
    fn throttle_notes() {
        let on = RtThrottle {
            runtime_us: 950_000,
            period_us: 1_000_000,
        };
        assert!(on.is_active());
        let note = on.note().unwrap();
        assert!(
            note.contains("950000") && note.contains("95 %") && note.contains("spin window"),
            "{note}"
        );
        let off = RtThrottle {
            runtime_us: -1,
            period_us: 1_000_000,
        };
        assert!(!off.is_active());
        assert!(off.note().unwrap().contains("off"));
        let full = RtThrottle {
            runtime_us: 1_000_000,
            period_us: 1_000_000,
        };
        assert_eq!(full.note(), None);
    }

    #[test]
    fn report_serialises_as_contract_rt_object() {
        let r = RtReport::new(vec![0], &RtGranted::default());
        assert_eq!(
            serde_json::to_string(&r).unwrap(),
            r#"{"cores":[0],"fifo_priority":null,"mlockall":false,"refused":[],"pm_qos_us":null,"pm_qos_held":false,"timer_slack_ns":0}"#
        );
        let back: RtReport = serde_json::from_str(
            r#"{"cores":[0,1],"fifo_priority":80,"mlockall":true,"refused":["x"]}"#,
        )
        .unwrap();
        assert_eq!(back.fifo_priority, Some(80));
        assert!(back.notes.is_empty());
    }

    #[test]
    fn merging_the_two_daemons_reports() {
        let plant = RtReport::new(
            vec![0],
            &RtGranted {
                fifo_priority: Some(80),
                mlockall: true,
                refused: vec![],
                notes: vec!["throttle".into()],
            },
        )
        .labelled("plant");
        let controller = RtReport::new(
            vec![1],
            &RtGranted {
                fifo_priority: None,
                mlockall: true,
                refused: vec![fifo_refusal(80, libc::EPERM)],
                notes: vec![],
            },
        )
        .labelled("controller");
        let m = plant.merge(&controller);
        assert_eq!(m.cores, vec![0, 1]);
        assert_eq!(m.fifo_priority, None, "only one daemon got FIFO");
        assert!(m.mlockall);
        assert_eq!(m.refused.len(), 1);
        assert!(m.refused[0].starts_with("controller: SCHED_FIFO 80 refused: EPERM"));
        assert_eq!(m.notes, vec!["plant: throttle".to_string()]);
        let both = plant.merge(&RtReport {
            fifo_priority: Some(70),
            ..plant.clone()
        });
        assert_eq!(
            (both.cores.clone(), both.fifo_priority),
            (vec![0], Some(70))
        );
        assert_eq!(both.notes.len(), 1, "the same note once");
    }
}
