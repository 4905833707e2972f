//! `bench --across-netns` (issue 12): zenoh between two hosts on one machine. Two network
//! namespaces joined by a veth pair ([`crate::netns`]): the controller's side (the pong,
//! controller-daemon) in A listens on `tcp/10.201.0.1:PORT`, the plant's side (the ping,
//! plant-daemon) in B connects to it, in a time namespace whose `CLOCK_MONOTONIC` is
//! [`OFFSET_S`] ahead: the clocks really differ, so only round trips are measured (the one-way
//! latencies are null).
//!
//! It runs, after the bench's own sections:
//!
//! 1. the zenoh ping-pong of every zenoh pair of the plan, across the namespaces
//!    (`across_netns.pingpong.<pair>`);
//! 2. Example 1 as a closed loop across the namespaces, with the plan's period and duration and
//!    the `blocking` wait (the plan's first zenoh wait if it has no `zenoh-blocking`): both
//!    daemons started by hand, their files merged as `fuzzloop merge` does
//!    (`across-netns/loop/`). Beside it: `sim`'s tail error for the same
//!    period and duration, the late commands of the bench's own `iceoryx2-predict` loop, and a
//!    census of the daemons' threads (name and allowed CPUs, read from `/proc/<pid>/task` at
//!    half the run): where zenoh's runtime threads run.
//!
//! It needs root (namespaces); without it `bench --across-netns` is refused before anything runs.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_transport::select::TransportKind;
use serde::Serialize;

use super::{BenchPlan, Binaries, Pair, PeerRole, pingpong};
use crate::args::{ConfigChoice, RunArgs, TransportArg};
use crate::error::ToolError;
use crate::netns::{self, NetnsPair, Side};

/// The plant side's `CLOCK_MONOTONIC` offset, seconds.
pub const OFFSET_S: i64 = 1000;
/// The zenoh port the controller side listens on (the namespaces are the bench's own).
pub const PORT: u16 = 7447;
/// The namespaces' name prefix.
pub const PREFIX: &str = "fzb";

/// `across_netns` of bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AcrossNetns {
    /// Side A (controller, pong) and side B (plant, ping): namespace names.
    pub namespaces: [String; 2],
    /// The zenoh endpoint the controller side listens on and the plant side connects to.
    pub endpoint: String,
    /// The plant side's `CLOCK_MONOTONIC` offset, seconds.
    pub plant_clock_offset_s: i64,
    /// The ping-pong across the namespaces, by pair (`zenoh-<wait>`).
    pub pingpong: BTreeMap<String, AcrossPingPong>,
    /// Example 1's closed loop across the namespaces (absent with `--no-loops`).
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub loop_: Option<AcrossLoop>,
}

/// One pair's ping-pong across two clocks.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AcrossPingPong {
    /// Round trip, on the ping's clock.
    pub rtt: Percentiles,
    /// rtt / 2.
    pub one_way: Percentiles,
    /// Always null: the two stamps are on two clocks.
    pub y_oneway: Option<Percentiles>,
    /// Always null.
    pub v_oneway: Option<Percentiles>,
    /// Round trips without an echo within 0.9 periods.
    pub lost: u64,
}

/// Example 1 across the namespaces.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AcrossLoop {
    /// Its directory, relative to `--out`.
    pub dir: String,
    /// The wait strategy of both daemons.
    pub wait: String,
    /// report.json's `transport`.
    pub transport: serde_json::Value,
    /// Loop period and duration.
    pub period_s: f64,
    /// The run's length.
    pub duration_s: f64,
    /// Ticks the plant ran.
    pub ticks: u64,
    /// Late commands (plant.csv's `late` summed).
    pub late_commands: u64,
    /// The same bench's `iceoryx2-predict` loop (all rounds): late commands and ticks.
    pub iceoryx2_late_commands: Option<[u64; 2]>,
    /// report.json's `latency_ns` (the round trips; no one-way phases across two clocks).
    pub latency_ns: serde_json::Value,
    /// report.json's `bounded`.
    pub bounded: bool,
    /// report.json's `aborted` reason.
    pub aborted: Option<String>,
    /// Tail RMS tracking error per output (report.json's window).
    pub tail_rms: Vec<Option<f64>>,
    /// `fuzzloop sim`'s, same example, period and duration.
    pub sim_tail_rms: Vec<Option<f64>>,
    /// tail_rms / sim_tail_rms − 1 per output.
    pub tail_rms_vs_sim: Vec<Option<f64>>,
    /// The daemons' threads at half the run.
    pub threads: BTreeMap<String, Vec<ThreadInfo>>,
}

/// One thread of a daemon.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ThreadInfo {
    /// Its id.
    pub tid: u32,
    /// `/proc/<pid>/task/<tid>/comm`.
    pub name: String,
    /// `Cpus_allowed_list` of its status.
    pub cpus: String,
}

/// Whether `bench --across-netns` can run: root. The error is a usage error (exit 2).
pub fn check_allowed() -> Result<(), ToolError> {
    if netns::is_root() {
        Ok(())
    } else {
        Err(ToolError::Usage(
            "--across-netns: needs root (it makes two network namespaces joined by a veth pair, \
             and a time namespace); run the bench as root, or leave the flag out"
                .into(),
        ))
    }
}

/// The zenoh endpoint of the controller side.
pub fn endpoint() -> String {
    format!("tcp/{}:{PORT}", netns::ADDR_A)
}

/// A command running `program` in its side: the controller's (pong) in A listening, the
/// plant's (ping) in B with the offset clock, connecting.
fn launch_in(pair: &NetnsPair, plant_side: bool, program: &Path) -> Command {
    let mut c = if plant_side {
        pair.command(Side::B, Some(OFFSET_S), program)
    } else {
        pair.command(Side::A, None, program)
    };
    c.env(
        if plant_side {
            "FUZZLOOP_ZENOH_CONNECT"
        } else {
            "FUZZLOOP_ZENOH_LISTEN"
        },
        endpoint(),
    );
    c
}

/// Runs the section (module docs). `iceoryx2_loop`: the bench's own `iceoryx2-predict` late
/// commands and ticks, if it ran.
pub fn run(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    iceoryx2_loop: Option<[u64; 2]>,
    progress: &mut dyn FnMut(&str),
) -> Result<AcrossNetns, ToolError> {
    let pair =
        NetnsPair::create(PREFIX).map_err(|e| ToolError::Daemon(format!("--across-netns: {e}")))?;
    let zenoh: Vec<Pair> = plan
        .pairs
        .iter()
        .copied()
        .filter(|p| p.transport == TransportKind::Zenoh)
        .collect();
    let zenoh = if zenoh.is_empty() {
        vec![Pair {
            transport: TransportKind::Zenoh,
            wait: WaitStrategy::Predict,
        }]
    } else {
        zenoh
    };
    // The loop's wait: blocking where the bench runs it (on 2 cores the spinning waits take the
    // CPU zenoh's rx threads need: docs/zenoh.md, "Which wait"), else the first of its zenoh
    // waits.
    let loop_wait = zenoh
        .iter()
        .find(|p| p.wait == WaitStrategy::Blocking)
        .unwrap_or(&zenoh[0])
        .wait;
    let sub = dir.join("across-netns");
    std::fs::create_dir_all(sub.join("hlog")).map_err(|e| ToolError::io(&sub, e))?;
    let mut pingpong = BTreeMap::new();
    let launch = |role: PeerRole, program: &Path| launch_in(&pair, role == PeerRole::Ping, program);
    let extra = ["--clocks-differ".to_string()];
    for p in &zenoh {
        progress(&format!("[across-netns] ping-pong {} ...", p.key()));
        let r =
            pingpong::run_pair_with(&launch, &extra, plan, bins, *p, plan.period, &p.key(), &sub)?;
        pingpong.insert(
            p.key(),
            AcrossPingPong {
                rtt: r.result.rtt,
                one_way: r.result.one_way,
                y_oneway: None,
                v_oneway: None,
                lost: r.result.lost,
            },
        );
    }
    let loop_ = if plan.no_loops {
        None
    } else {
        progress(&format!(
            "[across-netns] Example 1 for {}, {} ...",
            format_duration(plan.duration),
            Pair {
                transport: TransportKind::Zenoh,
                wait: loop_wait
            }
            .key()
        ));
        Some(run_loop(plan, bins, &pair, loop_wait, dir, iceoryx2_loop)?)
    };
    Ok(AcrossNetns {
        namespaces: [pair.a.clone(), pair.b.clone()],
        endpoint: endpoint(),
        plant_clock_offset_s: OFFSET_S,
        pingpong,
        loop_,
    })
}

/// Starts daemon `program` in its side with `args`, its output into `dir/<name>.log`.
fn spawn_daemon(
    pair: &NetnsPair,
    plant_side: bool,
    program: &Path,
    args: &[String],
    dir: &Path,
) -> Result<Child, ToolError> {
    let name = if plant_side { "plant" } else { "controller" };
    let log_path = dir.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).map_err(|e| ToolError::io(&log_path, e))?;
    let err = log.try_clone().map_err(|e| ToolError::io(&log_path, e))?;
    launch_in(pair, plant_side, program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err)
        .spawn()
        .map_err(|e| ToolError::Daemon(format!("cannot start {}: {e}", program.display())))
}

/// Waits for a daemon, at most `limit`; kills it (by its pid, our child) past that.
fn wait_daemon(child: &mut Child, name: &str, limit: Duration) -> Result<(), ToolError> {
    let t0 = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(s)) if s.success() => return Ok(()),
            Ok(Some(s)) => {
                return Err(ToolError::Daemon(format!(
                    "--across-netns: {name} failed ({s}); see across-netns/loop/{name}.log"
                )));
            }
            Ok(None) if t0.elapsed() > limit => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ToolError::Daemon(format!(
                    "--across-netns: {name} did not finish within {limit:?} (killed)"
                )));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(ToolError::Daemon(format!("--across-netns: {name}: {e}"))),
        }
    }
}

/// The threads of process `pid`: name and allowed CPUs.
pub fn threads_of(pid: u32) -> Vec<ThreadInfo> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let Some(tid) = e.file_name().to_str().and_then(|s| s.parse().ok()) else {
            continue;
        };
        let read = |f: &str| std::fs::read_to_string(e.path().join(f)).unwrap_or_default();
        let cpus = read("status")
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap_or("")
            .trim()
            .to_string();
        out.push(ThreadInfo {
            tid,
            name: read("comm").trim().to_string(),
            cpus,
        });
    }
    out.sort_by_key(|t| t.tid);
    out
}

/// The process a launcher's child runs the daemon in: the child itself (`ip netns exec`
/// execs it), or its one child (`unshare --fork`).
fn daemon_pid(child: &Child, forked: bool) -> u32 {
    if !forked {
        return child.id();
    }
    let path = format!("/proc/{0}/task/{0}/children", child.id());
    std::fs::read_to_string(path)
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|p| p.parse().ok()))
        .unwrap_or(child.id())
}

/// Example 1 across the namespaces (module docs, 2).
fn run_loop(
    plan: &BenchPlan,
    bins: &Binaries,
    pair: &NetnsPair,
    wait: WaitStrategy,
    dir: &Path,
    iceoryx2_loop: Option<[u64; 2]>,
) -> Result<AcrossLoop, ToolError> {
    let rel = "across-netns/loop";
    let out = dir.join(rel);
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).map_err(|e| ToolError::io(&out, e))?;
    // The bench's Example 1 (its cores, spin window, RT settings) with this loop's wait, period
    // and duration, planned and checked as `run` plans it, into `out/config.toml`: both daemons
    // read every setting from it, as under `run`.
    let config = super::loops::write_config(plan, &out)?;
    let loop_name = format!("b{}-across", std::process::id());
    let run_args = RunArgs {
        choice: ConfigChoice {
            example: None,
            config: Some(config),
        },
        duration: Some(plan.duration),
        period: Some(plan.period),
        out: Some(out.clone()),
        wait: Some(super::wait_arg(wait)),
        loop_name: Some(loop_name.clone()),
        transport: Some(TransportArg::Zenoh),
        no_plots: true,
        no_floor: true,
        force: true,
        ..RunArgs::default()
    };
    let run_plan = crate::run::plan(&run_args)?;
    let cfg_path = out.join("config.toml");
    std::fs::write(&cfg_path, &run_plan.config_text).map_err(|e| ToolError::io(&cfg_path, e))?;
    let args: Vec<String> = crate::run::daemon_args(&out, &loop_name)
        .into_iter()
        .map(|a| a.to_string_lossy().into_owned())
        .collect();
    let mut ctl = spawn_daemon(pair, false, &bins.daemons.controller, &args, &out)?;
    std::thread::sleep(Duration::from_millis(300));
    let mut plant = match spawn_daemon(pair, true, &bins.daemons.plant, &args, &out) {
        Ok(p) => p,
        Err(e) => {
            let _ = ctl.kill();
            let _ = ctl.wait();
            return Err(e);
        }
    };
    // The census at half the run (the handshake takes about a second).
    std::thread::sleep(Duration::from_secs(1) + plan.duration / 2);
    let mut threads = BTreeMap::new();
    threads.insert("plant".to_string(), threads_of(daemon_pid(&plant, true)));
    threads.insert(
        "controller".to_string(),
        threads_of(daemon_pid(&ctl, false)),
    );
    let limit = plan.duration + Duration::from_secs(60);
    let p = wait_daemon(&mut plant, "plant", limit);
    let c = wait_daemon(&mut ctl, "controller", Duration::from_secs(30));
    p?;
    c?;
    crate::run::merge_dir(&out, true, Default::default())?;
    let text = std::fs::read_to_string(out.join("report.json"))
        .map_err(|e| ToolError::io(&out.join("report.json"), e))?;
    let r: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ToolError::Daemon(format!("{rel}/report.json: {e}")))?;
    let rms = |v: &serde_json::Value| -> Vec<Option<f64>> {
        v["outputs"]
            .as_array()
            .map(|o| o.iter().map(|x| x["rms_err"].as_f64()).collect())
            .unwrap_or_default()
    };
    let tail_rms = rms(&r);
    let sim_tail_rms = sim_tail(plan)?;
    let tail_rms_vs_sim = tail_rms
        .iter()
        .zip(&sim_tail_rms)
        .map(|(a, b)| Some(a.as_ref()? / b.as_ref()? - 1.0))
        .collect();
    if !plan.keep_traces {
        for t in super::loops::TRACES {
            let _ = std::fs::remove_file(out.join(t));
        }
    }
    Ok(AcrossLoop {
        dir: rel.into(),
        wait: wait.to_string(),
        transport: r["transport"].clone(),
        period_s: plan.period.as_secs_f64(),
        duration_s: plan.duration.as_secs_f64(),
        ticks: r["ticks_run"]
            .as_u64()
            .or_else(|| r["ticks"].as_u64())
            .unwrap_or(0),
        late_commands: r["late_commands"].as_u64().unwrap_or(0),
        iceoryx2_late_commands: iceoryx2_loop,
        latency_ns: r["latency_ns"].clone(),
        bounded: r["bounded"].as_bool().unwrap_or(false),
        aborted: r["aborted"]["reason"].as_str().map(str::to_string),
        tail_rms,
        sim_tail_rms,
        tail_rms_vs_sim,
        threads,
    })
}

/// `fuzzloop sim --example 1`'s tail RMS error per output at the plan's period and duration.
fn sim_tail(plan: &BenchPlan) -> Result<Vec<Option<f64>>, ToolError> {
    let cfg = crate::sim::load_example(1)?;
    let settings = crate::sim::SimSettings::new(&cfg.file, Some(plan.period), Some(plan.duration))?;
    let o = crate::sim::run(&cfg, &settings)?;
    Ok(o.report.outputs.iter().map(|s| s.rms_err).collect())
}

/// µs with one decimal, from ns.
fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

/// bench.md's section: the round trips across the namespaces, the loop beside `sim` and the
/// iceoryx2 loop, and the daemons' threads.
pub fn markdown(a: &AcrossNetns) -> String {
    let mut s = format!(
        "\n## Across two network namespaces (zenoh, {}, plant clock +{} s)\n\n\
         | pair | rtt p50 µs | p90 | p99 | p99.9 | max | n | lost |\n|---|---:|---:|---:|---:|---:|---:|---:|\n",
        a.endpoint, a.plant_clock_offset_s
    );
    for (k, p) in &a.pingpong {
        let r = &p.rtt;
        s.push_str(&format!(
            "| {k} | {} | {} | {} | {} | {} | {} | {} |\n",
            us(r.p50),
            us(r.p90),
            us(r.p99),
            us(r.p999),
            us(r.max),
            r.count,
            p.lost
        ));
    }
    if let Some(l) = &a.loop_ {
        let cd = &l.latency_ns["control_delay"];
        let g = |k: &str| cd[k].as_u64().map_or("–".to_string(), us);
        s.push_str(&format!(
            "\nExample 1, {} s at T = {} ms, zenoh-{}: bounded {}, late commands {} of {} \
             (iceoryx2-predict in this bench: {}); round trip (control_delay) µs p50 {} p99 {} \
             p99.9 {} max {}; tail RMS {} against sim's {}.\n",
            l.duration_s,
            l.period_s * 1e3,
            l.wait,
            l.bounded,
            l.late_commands,
            l.ticks,
            l.iceoryx2_late_commands
                .map_or("not run".to_string(), |[a, b]| format!("{a} of {b}")),
            g("p50"),
            g("p99"),
            g("p999"),
            g("max"),
            fmt_list(&l.tail_rms),
            fmt_list(&l.sim_tail_rms),
        ));
        for (who, ts) in &l.threads {
            let list: Vec<String> = ts
                .iter()
                .map(|t| format!("{} [{}]", t.name, t.cpus))
                .collect();
            s.push_str(&format!(
                "\n{who}-daemon's {} threads (name [allowed CPUs]): {}\n",
                ts.len(),
                list.join(", ")
            ));
        }
    }
    s
}

fn fmt_list(v: &[Option<f64>]) -> String {
    v.iter()
        .map(|x| x.map_or("–".to_string(), |x| format!("{x:.4}")))
        .collect::<Vec<_>>()
        .join(" / ")
}
