//! (a) The transport floor: one pair's ping-pong, run as two `fuzzloop-bench-peer` processes (the pong on
//! the controller's core first, then the ping on the plant's core), and the helpers that start
//! and wait for any peer process. The peers themselves are in [`super::peer`].

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fuzzloop_rt::duration::format_duration;

use super::hist::{self, Hist};
use super::peer::PeerSummary;
use super::{BenchPlan, Binaries, Pair, PeerRole, PingPongResult};
use crate::error::ToolError;

/// A pair's ping-pong: bench.json's part and the histograms by phase.
#[derive(Debug, Clone)]
pub struct PairPingPong {
    /// `pingpong.<pair>`.
    pub result: PingPongResult,
    /// `rtt`, `one_way`, `y_oneway`, `v_oneway`.
    pub hists: BTreeMap<String, Hist>,
}

/// How a peer process is started: the command that runs the program (`fuzzloop-bench-peer`) for
/// a role, before its arguments. [`direct`] runs it as it is; `bench --across-netns` runs the
/// ping and the pong in two network namespaces ([`super::across`]).
pub type Launcher<'a> = &'a dyn Fn(PeerRole, &Path) -> Command;

/// The program itself, as it is.
pub fn direct(_: PeerRole, program: &Path) -> Command {
    Command::new(program)
}

/// Starts `fuzzloop-bench-peer --role <role> <args>`, its output into `dir/logs/<name>.log`.
pub fn spawn_peer(
    bins: &Binaries,
    role: PeerRole,
    args: &[String],
    dir: &Path,
    name: &str,
) -> Result<Child, ToolError> {
    spawn_peer_with(&direct, bins, role, args, dir, name)
}

/// [`spawn_peer`], started by `launch`.
pub fn spawn_peer_with(
    launch: Launcher<'_>,
    bins: &Binaries,
    role: PeerRole,
    args: &[String],
    dir: &Path,
    name: &str,
) -> Result<Child, ToolError> {
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| ToolError::io(&logs, e))?;
    let log_path = logs.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).map_err(|e| ToolError::io(&log_path, e))?;
    let err = log.try_clone().map_err(|e| ToolError::io(&log_path, e))?;
    let mut command = launch(role, &bins.peer);
    let role = match role {
        PeerRole::Ping => "ping",
        PeerRole::Pong => "pong",
        PeerRole::Timer => "timer",
    };
    command
        .arg("--role")
        .arg(role)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| {
            ToolError::Daemon(format!(
                "cannot start {} --role {role}: {e}",
                bins.peer.display()
            ))
        })
}

/// Waits for a peer to end, at most `limit_s` seconds (then kills it, by its pid). An exit other
/// than 0 is an error naming the peer.
pub fn wait_peer(child: &mut Child, name: &str, limit_s: f64) -> Result<(), ToolError> {
    let t0 = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return Ok(()),
            Ok(Some(status)) => {
                return Err(ToolError::Daemon(format!(
                    "bench-peer {name} failed ({status}); see logs/{name}.log"
                )));
            }
            Ok(None) if t0.elapsed().as_secs_f64() > limit_s => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ToolError::Daemon(format!(
                    "bench-peer {name} did not finish within {limit_s:.0} s (killed); see logs/{name}.log"
                )));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(ToolError::Daemon(format!("bench-peer {name}: {e}"))),
        }
    }
}

/// The peer arguments both sides share.
fn common_args(
    plan: &BenchPlan,
    pair: Pair,
    loop_name: &str,
    core: usize,
    interval: Duration,
) -> Vec<String> {
    let mut a = vec![
        "--transport".to_string(),
        pair.transport.to_string(),
        "--wait".into(),
        pair.wait.to_string(),
        "--loop-name".into(),
        loop_name.to_string(),
        "--core".into(),
        core.to_string(),
        "--interval".into(),
        format_duration(interval),
        "--spin-window".into(),
        format_duration(plan.spin_window),
    ];
    if plan.rt {
        a.push("--rt".into());
    }
    a
}

/// The pace of the hot floor: shorter than any spin window, so the ping never sleeps.
pub const HOT_INTERVAL: Duration = Duration::from_micros(20);

/// Runs `pair`'s ping-pong paced at `interval` (the loop's period, or [`HOT_INTERVAL`]) and reads
/// its results. `key` names its files (`pingpong-<key>.hlog`) and its loop.
pub fn run_pair(
    plan: &BenchPlan,
    bins: &Binaries,
    pair: Pair,
    interval: Duration,
    key: &str,
    dir: &Path,
) -> Result<PairPingPong, ToolError> {
    run_pair_with(&direct, &[], plan, bins, pair, interval, key, dir)
}

/// [`run_pair`] with both peers started by `launch` and `extra` added to both peers' arguments.
#[allow(clippy::too_many_arguments)]
pub fn run_pair_with(
    launch: Launcher<'_>,
    extra: &[String],
    plan: &BenchPlan,
    bins: &Binaries,
    pair: Pair,
    interval: Duration,
    key: &str,
    dir: &Path,
) -> Result<PairPingPong, ToolError> {
    let loop_name = format!("b{}-pp-{key}", std::process::id());
    let log = dir.join("hlog").join(format!("pingpong-{key}.hlog"));
    let _ = std::fs::remove_file(&log);
    let mut pong_args = common_args(plan, pair, &loop_name, plan.cores[1], interval);
    pong_args.extend(["--n".to_string(), plan.pingpong_n.to_string()]);
    pong_args.extend(extra.iter().cloned());
    let mut pong = spawn_peer_with(
        launch,
        bins,
        PeerRole::Pong,
        &pong_args,
        dir,
        &format!("pong-{key}"),
    )?;
    let mut ping_args = common_args(plan, pair, &loop_name, plan.cores[0], interval);
    ping_args.extend([
        "--n".to_string(),
        plan.pingpong_n.to_string(),
        "--out".into(),
        log.display().to_string(),
    ]);
    ping_args.extend(extra.iter().cloned());
    let mut ping = match spawn_peer_with(
        launch,
        bins,
        PeerRole::Ping,
        &ping_args,
        dir,
        &format!("ping-{key}"),
    ) {
        Ok(c) => c,
        Err(e) => {
            let _ = pong.kill();
            let _ = pong.wait();
            return Err(e);
        }
    };
    let limit = (plan.pingpong_n + plan.warmup()) as f64 * interval.as_secs_f64().max(1e-3) + 40.0;
    let ping_end = wait_peer(&mut ping, &format!("ping-{key}"), limit);
    let pong_end = wait_peer(&mut pong, &format!("pong-{key}"), 20.0);
    ping_end?;
    pong_end?;
    let hists = hist::read_log(&log)?;
    let summary = PeerSummary::read(&log.with_extension("json"))?;
    let p = |k: &str| hists.get(k).map(hist::percentiles).unwrap_or_default();
    Ok(PairPingPong {
        result: PingPongResult {
            rtt: p("rtt"),
            one_way: p("one_way"),
            y_oneway: p("y_oneway"),
            v_oneway: p("v_oneway"),
            lost: summary.lost,
        },
        hists,
    })
}
