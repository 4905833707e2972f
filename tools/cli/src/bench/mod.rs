//! `fuzzloop bench`: iceoryx2 against UDP, Unix datagram sockets and zenoh, side by side in one
//! run (issue 4; zenoh: issue 12, its loops' one-way phases empty: the daemons report none over
//! zenoh). With `--across-netns`, zenoh also across two network namespaces ([`across`]).
//!
//! One invocation runs, on the same two cores and with the same settings:
//!
//! 1. **(c) the timer baseline** ([`baseline`]): a bare [`Ticker`](fuzzloop_rt::ticker::Ticker)
//!    loop on the plant's core with no IPC — first with the loop's hybrid sleep-then-spin wait
//!    (`wake`), then sleeping only, as cyclictest does (`wake_sleep_only`). It shows how much of
//!    the loop's jitter is the kernel's (the VM's vCPU wake-up) and how much is the loop's.
//! 2. **(a) the transport floor** ([`pingpong`]): a ping-pong of one sample between two pinned
//!    processes (`fuzzloop-bench-peer --role ping|pong`, beside `fuzzloop`) for every transport
//!    and wait strategy, paced at the loop's period, n round trips: `rtt`, `one_way = rtt/2`,
//!    and the one-way latencies measured on the shared `CLOCK_MONOTONIC` (`y_oneway`,
//!    `v_oneway`).
//! 3. **(b) the closed loop** ([`loops`]): Example 1 at `--period` as `fuzzloop run` runs it
//!    (the same library calls: both daemons as child processes, `--transport`, `--wait`), for
//!    every transport and wait, `--rounds` times in interleaved order (A B C … A B C …), so that
//!    a drift in the machine's speed hits every pair alike. The rounds of a pair are merged.
//! 4. **the rate sweep** (`--sweep-period 2ms,1ms,…`): the default loop (`iceoryx2-predict`) at
//!    each period: late commands and the control delay.
//! 5. **the payload sweep** ([`payload`], issue 16): one message of 64 B … 4 MiB over iceoryx2
//!    zero-copy, a Unix stream socket and UDP, one-way, beside the machine's own copy of the
//!    bytes (`payload_sweep`, `payload_memcpy`; `payload-sweep.png`). `--quick` runs it too.
//! 6. **the cost of the law as the system grows** ([`size`], issue 16; not with `--quick`):
//!    `Controller::step` for n chains of m integrators, n ∈ {1, 2, 4, 8}, m ∈ {2, 3, 4}, both
//!    methods, in a virtual loop (compute p50/p99, the shortest period with p99 ≤ 25 % of T) and
//!    in short real loops at 1 ms and 500 µs with full spin (`system_size`; `system-size.png`).
//!
//! Then it prints one table ([`table`]) — per transport-wait pair and phase p50/p90/p99/p99.9/
//! p99.99/max, the ratio to `iceoryx2` with the same wait and to the default `iceoryx2-predict`,
//! the CPU of each pair — and issue 4's targets as measured ratios, and writes into `--out`:
//! `bench.json` (contract.md's shape, plus a few added fields), `bench.md` (the tables),
//! `bench-percentiles.png` ([`plot`]), and the HdrHistogram logs (`hlog/*.hlog`, the standard
//! interval-log format; `hlog/*.hgrm`, HdrHistogram's percentile-distribution text that its
//! online plotter reads). Every loop run's own directory (`loop/<pair>/round-<r>/`) keeps the
//! daemons' files, their per-tick traces only with `--keep-traces`. Before it starts it prints how long the whole run will take.

pub mod across;
pub mod baseline;
pub mod curves;
pub mod floor;
pub mod growth_table;
pub mod hist;
pub mod loops;
pub mod matrix;
pub mod payload;
pub mod peer;
pub mod pingpong;
pub mod plot;
pub mod size;
pub mod table;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Args, ValueEnum};
use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_transport::select::TransportKind;
use serde::Serialize;

use crate::args::{WaitArg, parse_duration_arg};
use crate::error::ToolError;

/// The SCHED_FIFO priority every bench process asks for with `--rt`.
pub const RT_PRIORITY: i32 = 80;

/// `fuzzloop bench`.
#[derive(Debug, Clone, Args, Default)]
pub struct BenchArgs {
    /// How long each closed-loop run lasts, with a unit; default 10s (--quick: 500ms).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub duration: Option<Duration>,
    /// The loop period T, also the ping-pong's pace; default 1ms.
    #[arg(long, value_name = "PERIOD", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub period: Option<Duration>,
    /// The plant's core and the controller's core (ping on the first, pong on the second),
    /// `A,B`; default: Example 1's `loop.plant_core,loop.controller_core` (0,1).
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub cores: Option<Vec<usize>>,
    /// The transports, in this order; default iceoryx2,udp,uds,zenoh.
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_parser = clap::value_parser!(TransportKind))]
    pub transports: Option<Vec<TransportKind>>,
    /// The wait strategies, in this order; default spin,predict,blocking.
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_enum)]
    pub waits: Option<Vec<WaitArg>>,
    /// SCHED_FIFO 80 and mlockall for every process (refusals are reported, not fatal).
    #[arg(long)]
    pub rt: bool,
    /// Where to write; default runs/bench-<UTC timestamp>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into a non-empty --out: the files fuzzloop writes there (docs/files.md) are removed
    /// first, anything else is left. Without it a non-empty --out is refused (exit 2).
    #[arg(long)]
    pub force: bool,
    /// A short smoke run (for CI): 300 round trips, 0.5 s loops, one round, 0.2 s baselines.
    #[arg(long)]
    pub quick: bool,
    /// Also run the default loop (iceoryx2-predict) at each of these periods:
    /// `2ms,1ms,500us,200us,100us`.
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub sweep_period: Option<Vec<Duration>>,
    /// How many interleaved rounds of closed-loop runs; default 2 (--quick: 1).
    #[arg(long, value_name = "N")]
    pub rounds: Option<u32>,
    /// Ping-pong round trips per pair; default 5000 (--quick: 300).
    #[arg(long, value_name = "N")]
    pub pingpong_n: Option<u64>,
    /// How long each of the four timer baseline modes runs; default 3s (--quick: 200ms).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub baseline_duration: Option<Duration>,
    /// The spin window of every hybrid wait; default Example 1's `loop.spin_window` (50us).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub spin_window: Option<Duration>,
    /// How long the stall floor spins on each loop core alone, and then on both at once;
    /// default 5s (--quick: 500ms).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration_arg, allow_hyphen_values = true)]
    pub floor_duration: Option<Duration>,
    /// Skip the closed-loop runs and the RT matrix (only the floors and the baseline).
    #[arg(long)]
    pub no_loops: bool,
    /// Skip the cost-of-the-law table (issue 16; the full bench runs it, --quick never does).
    #[arg(long)]
    pub no_size: bool,
    /// Keep every loop run's per-tick traces (trace.csv, plant.csv, controller.csv: about
    /// 250 MB for a full bench). Without it they are removed once read; the reports, logs and
    /// HdrHistogram logs stay.
    #[arg(long)]
    pub keep_traces: bool,
    /// Also run zenoh across two network namespaces joined by a veth pair, the plant's side with
    /// its clock 1000 s ahead (issue 12): the zenoh ping-pongs and Example 1's closed loop
    /// (`across_netns` in bench.json). Root only.
    #[arg(long)]
    pub across_netns: bool,
}

/// The role of a `fuzzloop-bench-peer` process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PeerRole {
    /// The ping-pong's initiator (the plant's side of the transport), on the plant's core.
    Ping,
    /// The ping-pong's echo (the controller's side), on the controller's core.
    Pong,
    /// The timer baseline.
    Timer,
}

/// `fuzzloop-bench-peer`'s command line: one process of the benchmark, started by `bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchPeerArgs {
    /// Which process this is.
    #[arg(long, value_enum)]
    pub role: PeerRole,
    /// The transport (ping, pong).
    #[arg(long, default_value = "iceoryx2", value_parser = clap::value_parser!(TransportKind))]
    pub transport: TransportKind,
    /// The wait strategy (ping, pong).
    #[arg(long, value_enum, default_value_t = WaitArg::Predict)]
    pub wait: WaitArg,
    /// The loop name ping and pong meet on.
    #[arg(long, default_value = "bench")]
    pub loop_name: String,
    /// The core to pin to.
    #[arg(long, default_value_t = 0)]
    pub core: usize,
    /// Round trips (ping).
    #[arg(long, default_value_t = 1000)]
    pub n: u64,
    /// The ping's pace, and the timer's period.
    #[arg(long, value_parser = parse_duration_arg, default_value = "1ms", allow_hyphen_values = true)]
    pub interval: Duration,
    /// The spin window of the hybrid waits.
    #[arg(long, value_parser = parse_duration_arg, default_value = "50us", allow_hyphen_values = true)]
    pub spin_window: Duration,
    /// How long each timer mode runs (timer).
    #[arg(long, value_parser = parse_duration_arg, default_value = "5s", allow_hyphen_values = true)]
    pub duration: Duration,
    /// SCHED_FIFO and mlockall.
    #[arg(long)]
    pub rt: bool,
    /// The HdrHistogram log to write (ping, timer); a `.json` beside it gets the counts.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Ping and pong run on two clocks (`bench --across-netns`: the ping in a time namespace of
    /// its own): the ping records no one-way latency, the pong puts the ping's grid on its own
    /// clock.
    #[arg(long)]
    pub clocks_differ: bool,
}

/// A transport and a wait strategy: `iceoryx2-predict`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    /// The transport.
    pub transport: TransportKind,
    /// The wait strategy.
    pub wait: WaitStrategy,
}

impl Pair {
    /// The default loop: `iceoryx2-predict`.
    pub const DEFAULT: Pair = Pair {
        transport: TransportKind::Iceoryx2,
        wait: WaitStrategy::Predict,
    };

    /// `<transport>-<wait>`, as bench.json's keys.
    pub fn key(&self) -> String {
        format!("{}-{}", self.transport, self.wait)
    }

    /// iceoryx2 with this pair's wait.
    pub fn iceoryx2_same_wait(&self) -> Pair {
        Pair {
            transport: TransportKind::Iceoryx2,
            wait: self.wait,
        }
    }
}

/// `WaitArg` (the command line's) to the config's `WaitStrategy`, and back.
pub fn wait_arg(w: WaitStrategy) -> WaitArg {
    match w {
        WaitStrategy::Spin => WaitArg::Spin,
        WaitStrategy::Predict => WaitArg::Predict,
        WaitStrategy::Blocking => WaitArg::Blocking,
    }
}

/// Everything `bench` will do, resolved from the command line.
#[derive(Debug, Clone)]
pub struct BenchPlan {
    /// The output directory.
    pub out: PathBuf,
    /// The loop period (and the ping-pong pace).
    pub period: Duration,
    /// Each loop run's length.
    pub duration: Duration,
    /// Plant (ping, timer) core, controller (pong) core.
    pub cores: [usize; 2],
    /// Transports × waits, in the order given.
    pub pairs: Vec<Pair>,
    /// Interleaved loop rounds.
    pub rounds: u32,
    /// Ping-pong round trips per pair.
    pub pingpong_n: u64,
    /// Each timer baseline mode's length.
    pub baseline: Duration,
    /// The spin window.
    pub spin_window: Duration,
    /// `--rt`.
    pub rt: bool,
    /// `--quick`.
    pub quick: bool,
    /// `--sweep-period`.
    pub sweep: Vec<Duration>,
    /// `--no-loops`.
    pub no_loops: bool,
    /// `--keep-traces`.
    pub keep_traces: bool,
    /// The stall floor's length, per core alone and for both at once.
    pub floor: Duration,
    /// Example 1's `loop.command_deadline` (a fraction of T).
    pub command_deadline: f64,
    /// The RT matrix's settings ([`matrix`]).
    pub matrix: Vec<matrix::Setting>,
    /// The payload sweep ([`payload`]).
    pub payload: payload::SweepPlan,
    /// The cost table ([`size`]); `None` with `--quick` or `--no-size`.
    pub size: Option<size::SizePlan>,
    /// `--across-netns` ([`across`]).
    pub across_netns: bool,
}

/// Start-up and shut-down of one closed-loop run (two daemons, handshake, merge), for the
/// estimate.
const LOOP_OVERHEAD_S: f64 = 0.5;
/// Start-up of one ping-pong pair.
const PINGPONG_OVERHEAD_S: f64 = 0.6;

impl BenchPlan {
    /// Resolves the command line (defaults, `--quick`), checking it. Errors name the flag.
    pub fn new(a: &BenchArgs) -> Result<Self, ToolError> {
        let q = a.quick;
        if a.across_netns {
            across::check_allowed()?;
        }
        let (_, example) = crate::builtin::example(1)
            .ok_or_else(|| ToolError::Usage("the built-in Example 1 is missing".into()))?;
        let file = crate::sim::FullConfig::from_toml(example)?;
        let cores = resolve_cores(a, &file)?;
        let (transports, pairs) = resolve_pairs(a)?;
        let Timing {
            period,
            duration,
            spin_window,
            sweep,
        } = resolve_timing(a, file.loop_.spin_window)?;
        let rounds = a.rounds.unwrap_or(if q { 1 } else { 2 });
        if rounds == 0 {
            return Err(ToolError::Usage("--rounds: must be at least 1".into()));
        }
        let pingpong_n = a.pingpong_n.unwrap_or(if q { 300 } else { 5_000 });
        if pingpong_n == 0 {
            return Err(ToolError::Usage("--pingpong-n: must be at least 1".into()));
        }
        Ok(BenchPlan {
            out: a
                .out
                .clone()
                .unwrap_or_else(|| fuzzloop_rt::out_dir::default_out_dir("bench")),
            period,
            duration,
            cores,
            pairs,
            rounds,
            pingpong_n,
            baseline: a.baseline_duration.unwrap_or(if q {
                Duration::from_millis(200)
            } else {
                Duration::from_secs(3)
            }),
            spin_window,
            rt: a.rt,
            quick: q,
            sweep,
            no_loops: a.no_loops,
            keep_traces: a.keep_traces,
            floor: a.floor_duration.unwrap_or(if q {
                Duration::from_millis(500)
            } else {
                Duration::from_secs(5)
            }),
            command_deadline: file.loop_.command_deadline,
            matrix: if a.no_loops {
                Vec::new()
            } else {
                matrix::settings(q)
            },
            payload: payload::SweepPlan {
                cores,
                sizes: payload::SIZES.to_vec(),
                // --transports' order, those the sweep knows.
                transports: transports
                    .iter()
                    .map(|t| t.to_string())
                    .filter(|t| payload::TRANSPORTS.contains(&t.as_str()))
                    .collect(),
                n: if q { 30 } else { 1_000 },
                warmup: if q { 5 } else { 50 },
            },
            size: (!q && !a.no_size).then(|| {
                let mut sp = size::SizePlan::full(cores[1]);
                if a.no_loops {
                    sp.real = None;
                }
                sp
            }),
            across_netns: a.across_netns,
        })
    }

    /// The plant's command deadline, `command_deadline`·T.
    pub fn deadline(&self) -> Duration {
        Duration::from_secs_f64(self.period.as_secs_f64() * self.command_deadline)
    }

    /// The spin pairs of the hot floor: one per transport (`<transport>-spin`).
    pub fn hot_pairs(&self) -> Vec<Pair> {
        let mut out: Vec<Pair> = Vec::new();
        for p in &self.pairs {
            let hot = Pair {
                transport: p.transport,
                wait: WaitStrategy::Spin,
            };
            if !out.contains(&hot) {
                out.push(hot);
            }
        }
        out
    }

    /// Ping-pong warm-up round trips (not recorded).
    pub fn warmup(&self) -> u64 {
        (self.pingpong_n / 10).clamp(10, 200)
    }

    /// How long the whole run should take, in seconds: (stall floor, baseline, ping-pong, loops,
    /// RT matrix, sweep, payload sweep, cost table).
    pub fn estimate_s(&self) -> [f64; 8] {
        let n = self.pairs.len() as f64;
        let baseline = 4.0 * self.baseline.as_secs_f64() + 0.3;
        let trips = (self.pingpong_n + self.warmup()) as f64;
        let pingpong = n * (trips * self.period.as_secs_f64() + PINGPONG_OVERHEAD_S)
            + self.hot_pairs().len() as f64
                * (trips * pingpong::HOT_INTERVAL.as_secs_f64() + PINGPONG_OVERHEAD_S);
        let loops = if self.no_loops {
            0.0
        } else {
            n * self.rounds as f64 * (self.duration.as_secs_f64() + LOOP_OVERHEAD_S)
        };
        let sweep = self.sweep.len() as f64 * (self.duration.as_secs_f64() + LOOP_OVERHEAD_S);
        let floor = 3.0 * self.floor.as_secs_f64();
        let matrix = self.matrix.len() as f64
            * self.rounds as f64
            * (self.duration.as_secs_f64() + LOOP_OVERHEAD_S);
        let payload = self.payload.estimate_s();
        let size = self.size.as_ref().map_or(0.0, size::SizePlan::estimate_s);
        [
            floor, baseline, pingpong, loops, matrix, sweep, payload, size,
        ]
    }

    /// The RT arguments of a config (`loop.fifo_priority`, `loop.mlockall`).
    pub fn fifo(&self) -> Option<i32> {
        self.rt.then_some(RT_PRIORITY)
    }
}

/// `--cores`, or Example 1's plant and controller cores: two different cores that exist.
fn resolve_cores(a: &BenchArgs, file: &crate::sim::FullConfig) -> Result<[usize; 2], ToolError> {
    let cores = match a.cores.as_deref() {
        None => [file.loop_.plant_core, file.loop_.controller_core],
        Some([p, c]) if p != c => [*p, *c],
        Some(other) => {
            return Err(ToolError::Usage(format!(
                "--cores: expected two different cores `A,B` (plant, controller), got {other:?}"
            )));
        }
    };
    let available = fuzzloop_rt::affinity::available_cores();
    for c in cores {
        if !available.is_empty() && !available.contains(&c) {
            return Err(ToolError::Usage(format!(
                "--cores: core {c} does not exist; the available cores are {available:?}"
            )));
        }
    }
    Ok(cores)
}

/// `--transports` (in their order) and the pairs of `--transports` × `--waits`, without
/// repeats; at least one.
fn resolve_pairs(a: &BenchArgs) -> Result<(Vec<TransportKind>, Vec<Pair>), ToolError> {
    let transports = a
        .transports
        .clone()
        .unwrap_or_else(|| TransportKind::ALL.to_vec());
    let waits: Vec<WaitStrategy> = a
        .waits
        .clone()
        .unwrap_or_else(|| vec![WaitArg::Spin, WaitArg::Predict, WaitArg::Blocking])
        .into_iter()
        .map(WaitStrategy::from)
        .collect();
    let mut pairs = Vec::new();
    for &transport in &transports {
        for &wait in &waits {
            let p = Pair { transport, wait };
            if !pairs.contains(&p) {
                pairs.push(p);
            }
        }
    }
    if pairs.is_empty() {
        return Err(ToolError::Usage(
            "--transports / --waits: nothing to run".into(),
        ));
    }
    Ok((transports, pairs))
}

/// The plan's times, resolved by [`resolve_timing`].
struct Timing {
    /// `--period`.
    period: Duration,
    /// `--duration`.
    duration: Duration,
    /// `--spin-window`.
    spin_window: Duration,
    /// `--sweep-period`.
    sweep: Vec<Duration>,
}

/// `--period`, `--duration`, `--spin-window` (default `default_spin`) and `--sweep-period`,
/// checked against each other.
fn resolve_timing(a: &BenchArgs, default_spin: Duration) -> Result<Timing, ToolError> {
    let period = a.period.unwrap_or(Duration::from_millis(1));
    let duration = a.duration.unwrap_or(if a.quick {
        Duration::from_millis(500)
    } else {
        Duration::from_secs(10)
    });
    if duration < period * 10 {
        return Err(ToolError::Usage(format!(
            "--duration: must be at least 10 periods ({}), got {}",
            format_duration(period * 10),
            format_duration(duration)
        )));
    }
    let spin_window = a.spin_window.unwrap_or(default_spin);
    if spin_window >= period {
        return Err(ToolError::Usage(format!(
            "--spin-window: {} must be shorter than the period {}",
            format_duration(spin_window),
            format_duration(period)
        )));
    }
    let sweep = a.sweep_period.clone().unwrap_or_default();
    if let Some(p) = sweep.iter().find(|p| p.is_zero() || duration < **p * 10) {
        return Err(ToolError::Usage(format!(
            "--sweep-period: {} does not fit 10 times into --duration {}",
            format_duration(*p),
            format_duration(duration)
        )));
    }
    Ok(Timing {
        period,
        duration,
        spin_window,
        sweep,
    })
}

/// `machine` of bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Machine {
    /// Online CPUs.
    pub cpus: usize,
    /// `/proc/cpuinfo`'s model name.
    pub cpu_model: String,
    /// `uname -r`.
    pub kernel: String,
    /// `/proc/sys/kernel/sched_rt_runtime_us` / `sched_rt_period_us` (an addition).
    pub rt_throttle_us: Option<[i64; 2]>,
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == "model name").then(|| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| "unknown".into());
        let cpus = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        Machine {
            cpus,
            cpu_model,
            kernel,
            rt_throttle_us: fuzzloop_rt::affinity::RtThrottle::read()
                .map(|t| [t.runtime_us, t.period_us]),
        }
    }
}

/// `settings` of bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Settings {
    /// The loop period T.
    pub period_s: f64,
    /// Each loop run's length.
    pub duration_s_per_loop: f64,
    /// Plant core, controller core.
    pub cores: [usize; 2],
    /// What the loop daemons were granted (merged over every run).
    pub rt: RtReport,
    /// Additions: the rest of the plan.
    pub rounds: u32,
    /// Ping-pong round trips per pair (after the warm-up).
    pub pingpong_n: u64,
    /// The ping-pong's pace (= the period).
    pub pingpong_interval_s: f64,
    /// The spin window of every hybrid wait.
    pub spin_window_s: f64,
    /// Each timer baseline mode's length.
    pub baseline_duration_s: f64,
    /// The stall floor's length, each core alone and both at once.
    pub floor_s: f64,
    /// Example 1's `loop.command_deadline` (a fraction of T).
    pub command_deadline: f64,
    /// The pairs, in run order.
    pub pairs: Vec<String>,
    /// `--quick`.
    pub quick: bool,
    /// The command line.
    pub command: String,
    /// When it started (UTC).
    pub started_utc: String,
    /// How long it took.
    pub wall_s: f64,
    /// `/proc/loadavg`'s 1, 5 and 15 minute load averages when it started and when it ended: how
    /// busy the machine was with other work (this bench itself keeps about 1 to 2 busy).
    pub loadavg: [[f64; 3]; 2],
}

/// `/proc/loadavg`'s three load averages (zeros where it cannot be read).
pub fn loadavg() -> [f64; 3] {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut it = text.split_whitespace().map(|v| v.parse().unwrap_or(0.0));
    [
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
    ]
}

/// One pair's ping-pong in bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PingPongResult {
    /// Round trip: the ping's publish to its receipt of the echo.
    pub rtt: Percentiles,
    /// rtt / 2.
    pub one_way: Percentiles,
    /// Addition: ping publish → pong receive, on the shared CLOCK_MONOTONIC.
    pub y_oneway: Percentiles,
    /// Addition: pong publish → ping receive.
    pub v_oneway: Percentiles,
    /// Addition: round trips that got no echo within 0.9 periods.
    pub lost: u64,
}

/// CPU of the two daemons of a loop, % of one core.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct CpuPct {
    /// plant-daemon.
    pub plant: f64,
    /// controller-daemon.
    pub controller: f64,
}

/// One pair's closed loop in bench.json (its rounds merged).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LoopResult {
    /// Plant wake-up lateness.
    pub wake: Percentiles,
    /// Plant publish → controller receive.
    pub y_oneway: Percentiles,
    /// Controller step.
    pub compute: Percentiles,
    /// Controller publish → plant receive.
    pub v_oneway: Percentiles,
    /// Deadline → command at the plant.
    pub control_delay: Percentiles,
    /// Ticks whose command came too late, over all rounds.
    pub late_commands: u64,
    /// Ticks, over all rounds.
    pub ticks: u64,
    /// CPU of each daemon over its wall time (all rounds).
    pub cpu_pct: CpuPct,
    /// Addition: overruns over all rounds.
    pub overruns: u64,
    /// Addition: the runs merged here (their directories, relative to --out).
    pub runs: Vec<String>,
    /// Addition: runs that stopped early, with the reason.
    pub aborted: Vec<String>,
}

/// `timer_baseline` of bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TimerBaseline {
    /// Ticker wake-up lateness with the loop's hybrid sleep-then-spin (timer slack 1 ns, as the
    /// daemons).
    pub wake: Percentiles,
    /// Addition: the same ticker sleeping only (no spin window): the kernel's wake-up, as
    /// cyclictest measures it.
    pub wake_sleep_only: Percentiles,
    /// Addition: `wake` with the thread's default timer slack (50 µs) instead of the daemons' 1 ns.
    pub wake_default_slack: Percentiles,
    /// Addition: `wake_sleep_only` with the default timer slack.
    pub wake_sleep_only_default_slack: Percentiles,
}

/// One period of the sweep.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SweepPoint {
    /// The period.
    pub period_s: f64,
    /// Late commands.
    pub late_commands: u64,
    /// Ticks.
    pub ticks: u64,
    /// Deadline → command at the plant.
    pub control_delay: Percentiles,
    /// Addition: late_commands / ticks, %.
    pub late_pct: f64,
    /// Addition: overruns.
    pub overruns: u64,
    /// Addition: the run stopped early, with the reason.
    pub aborted: Option<String>,
}

/// One of issue 4's targets, as measured.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Target {
    /// What is compared (`ping-pong one_way p50, udp-spin / iceoryx2-spin`).
    pub name: String,
    /// The measured figure (a ratio, or µs, or %).
    pub value: Option<f64>,
    /// The target, in words (`>= 5`).
    pub target: String,
    /// Whether it was met (`None`: not measured in this run).
    pub met: Option<bool>,
}

/// The `schema_version` of bench.json (contract.md, "JSON files").
pub const SCHEMA_VERSION: u32 = 1;

/// `bench.json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BenchReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The machine.
    pub machine: Machine,
    /// The settings.
    pub settings: Settings,
    /// The transport floor, by pair, paced at the loop's period.
    pub pingpong: BTreeMap<String, PingPongResult>,
    /// Addition: the hot floor — back to back (20 µs pace), spinning — per `<transport>-spin`.
    pub pingpong_hot: BTreeMap<String, PingPongResult>,
    /// The closed loop, by pair.
    #[serde(rename = "loop")]
    pub loops: BTreeMap<String, LoopResult>,
    /// The timer baseline.
    pub timer_baseline: TimerBaseline,
    /// The rate sweep, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep: Option<Vec<SweepPoint>>,
    /// The stall floor ([`floor`]): `core<N>` alone and `both` at once.
    pub stall_floor: BTreeMap<String, floor::FloorEntry>,
    /// The RT matrix ([`matrix`]), by setting.
    pub rt_matrix: BTreeMap<String, matrix::MatrixResult>,
    /// The payload sweep ([`payload`]): transport → size in bytes → `{"one_way": P}`.
    pub payload_sweep: payload::PayloadSweep,
    /// Addition: one core's copy of each size (`memcpy`), beside the payload sweep.
    pub payload_memcpy: payload::MemcpyFloor,
    /// Addition: the cost of the law as the system grows ([`size`]); the full bench only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system_size: Option<size::SizeReport>,
    /// Addition: issue 4's targets, as measured.
    pub targets: Vec<Target>,
    /// Addition (issue 12): zenoh across two network namespaces, with `--across-netns`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub across_netns: Option<across::AcrossNetns>,
}

/// What `fuzzloop bench` did.
#[derive(Debug, Clone)]
pub struct BenchOutcome {
    /// The output directory.
    pub dir: PathBuf,
    /// bench.json's content.
    pub report: BenchReport,
    /// The files written.
    pub files: Vec<PathBuf>,
}

/// The binary of the bench's peer processes ([`peer`]), beside `fuzzloop`.
pub const PEER_BIN: &str = "fuzzloop-bench-peer";

/// Where the bench's processes come from: `fuzzloop-bench-peer` and the daemons of the same
/// build.
#[derive(Debug, Clone)]
pub struct Binaries {
    /// `fuzzloop-bench-peer`.
    pub peer: PathBuf,
    /// The daemons.
    pub daemons: crate::run::DaemonBins,
}

impl Binaries {
    /// The binaries of this build. `fuzzloop-bench-peer`: beside `fuzzloop` (the running
    /// executable, or, from a test binary, the `fuzzloop` beside it); an error naming the path
    /// when it is not there.
    pub fn of_this_build() -> Result<Self, ToolError> {
        let exe = std::env::current_exe()
            .map_err(|e| ToolError::Daemon(format!("cannot locate fuzzloop itself: {e}")))?;
        let fuzzloop = if exe.file_stem().is_some_and(|s| s == "fuzzloop") {
            exe
        } else {
            crate::runner::supervise::sibling_binary("fuzzloop").map_err(ToolError::Daemon)?
        };
        let peer = fuzzloop.with_file_name(format!("{PEER_BIN}{}", std::env::consts::EXE_SUFFIX));
        if !peer.is_file() {
            return Err(ToolError::Daemon(format!(
                "{PEER_BIN} not found at {} (fuzzloop bench runs its ping-pong and timer \
                 processes with it, from beside {}); build it with \
                 `cargo build -p fuzzloop-tools --bins`",
                peer.display(),
                fuzzloop.display()
            )));
        }
        Ok(Binaries {
            peer,
            daemons: crate::run::DaemonBins::of_this_build()?,
        })
    }
}

/// Formats seconds as `4 min 20 s` or `35 s`.
pub fn human_s(s: f64) -> String {
    let s = s.round() as u64;
    if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

fn progress(out: &mut dyn Write, text: &str) {
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

/// Runs the whole benchmark (module docs) and writes its files. Progress goes to `out`; the
/// caller prints `wrote <dir>` last.
pub fn run(
    args: &BenchArgs,
    command: &str,
    bins: &Binaries,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<BenchOutcome, ToolError> {
    let plan = BenchPlan::new(args)?;
    let dir = plan.out.clone();
    crate::runner::out::prepare_out(&dir, args.force)?;
    std::fs::create_dir_all(dir.join("hlog")).map_err(|e| ToolError::io(&dir, e))?;
    let started = std::time::Instant::now();
    let load0 = loadavg();
    let started_utc = fuzzloop_rt::out_dir::utc_stamp(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
    );
    announce_plan(&plan, out);
    let (stall_floor, timer) = run_floor_and_baseline(&plan, bins, &dir, stop, out)?;
    let pp = run_pingpongs(&plan, bins, &dir, stop, out)?;
    let (payload_sweep, payload_memcpy) = run_payload_sweep(&plan, stop, out)?;
    let (loop_runs, rt) = run_closed_loops(&plan, bins, &dir, stop, out)?;
    let rt_matrix = run_rt_matrix(&plan, bins, &dir, stop, out)?;
    let sweep = run_rate_sweep(&plan, bins, &dir, stop, out)?;
    let across_netns = if plan.across_netns {
        let ice = loop_runs.get(&Pair::DEFAULT.key()).map(|r| {
            let l = r.result();
            [l.late_commands, l.ticks]
        });
        let a = across::run(&plan, bins, &dir, ice, &mut |t| progress(out, t))?;
        check_stop(stop)?;
        Some(a)
    } else {
        None
    };

    // The cost of the law as the system grows (issue 16).
    let system_size = match &plan.size {
        Some(sp) => Some(size::run(sp, &plan, bins, &dir, stop, &mut |t| {
            progress(out, t)
        })?),
        None => None,
    };

    let loops_json: BTreeMap<String, LoopResult> = loop_runs
        .iter()
        .map(|(k, r)| (k.clone(), r.result()))
        .collect();
    let settings = Settings {
        period_s: plan.period.as_secs_f64(),
        duration_s_per_loop: plan.duration.as_secs_f64(),
        cores: plan.cores,
        rt: rt.unwrap_or_else(|| RtReport {
            cores: plan.cores.to_vec(),
            ..Default::default()
        }),
        rounds: plan.rounds,
        pingpong_n: plan.pingpong_n,
        pingpong_interval_s: plan.period.as_secs_f64(),
        spin_window_s: plan.spin_window.as_secs_f64(),
        baseline_duration_s: plan.baseline.as_secs_f64(),
        floor_s: plan.floor.as_secs_f64(),
        command_deadline: plan.command_deadline,
        pairs: plan.pairs.iter().map(Pair::key).collect(),
        quick: plan.quick,
        command: command.to_string(),
        started_utc,
        wall_s: started.elapsed().as_secs_f64(),
        loadavg: [load0, loadavg()],
    };
    let mut report = BenchReport {
        schema_version: SCHEMA_VERSION,
        machine: Machine::this(),
        settings,
        pingpong: pp.paced,
        pingpong_hot: pp.hot,
        loops: loops_json,
        timer_baseline: timer.result.clone(),
        sweep,
        stall_floor,
        rt_matrix,
        payload_sweep,
        payload_memcpy,
        system_size,
        targets: Vec::new(),
        across_netns,
    };
    report.targets = table::targets(&report);

    let (files, md) = write_files(&plan, &dir, &report, &timer, &pp.hists, &loop_runs)?;
    progress(out, "");
    progress(out, &md);
    Ok(BenchOutcome { dir, report, files })
}

/// Prints what the run will do and how long it should take, phase by phase.
fn announce_plan(plan: &BenchPlan, out: &mut dyn Write) {
    let [tf, tb, tp, tl, tm, ts, tpl, tsz] = plan.estimate_s();
    progress(
        out,
        &format!(
            "fuzzloop bench: {} pairs ({}), cores {},{}, T = {}{}; this will take about {} \
             (stall floor {}, timer baseline {}, ping-pong {} x {} round trips {}, closed loop {} x {} round(s) \
             of {} {}, RT matrix {} settings {}{}, payload sweep {}{})",
            plan.pairs.len(),
            plan.pairs
                .iter()
                .map(Pair::key)
                .collect::<Vec<_>>()
                .join(" "),
            plan.cores[0],
            plan.cores[1],
            format_duration(plan.period),
            if plan.rt { ", --rt" } else { "" },
            human_s(tf + tb + tp + tl + tm + ts + tpl + tsz),
            human_s(tf),
            human_s(tb),
            plan.pairs.len(),
            plan.pingpong_n,
            human_s(tp),
            plan.pairs.len(),
            plan.rounds,
            format_duration(plan.duration),
            human_s(tl),
            plan.matrix.len(),
            human_s(tm),
            if plan.sweep.is_empty() {
                String::new()
            } else {
                format!(", sweep of {} periods {}", plan.sweep.len(), human_s(ts))
            },
            human_s(tpl),
            if plan.size.is_some() {
                format!(", cost table {}", human_s(tsz))
            } else {
                String::new()
            }
        ),
    );
}

/// The stall floor, first (what no loop here can beat), then (c) the timer baseline, on a
/// quiet machine.
fn run_floor_and_baseline(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<(BTreeMap<String, floor::FloorEntry>, baseline::Baseline), ToolError> {
    progress(
        out,
        &format!(
            "[0/4] stall floor: spinning on core {}, on core {}, then on both, {} each ...",
            plan.cores[0],
            plan.cores[1],
            format_duration(plan.floor)
        ),
    );
    let (stall_floor, _) = floor::bench_floor(&plan.cores, plan.floor, plan.deadline())?;
    check_stop(stop)?;

    progress(out, "[1/4] timer baseline (no IPC) ...");
    let timer = baseline::run(plan, bins, dir)?;
    check_stop(stop)?;
    Ok((stall_floor, timer))
}

/// The ping-pongs of [`run_pingpongs`]: bench.json's two parts and every histogram by tag.
struct PingPongs {
    /// `pingpong`, by pair, paced at the loop's period.
    paced: BTreeMap<String, PingPongResult>,
    /// `pingpong_hot`, by `<transport>-spin`.
    hot: BTreeMap<String, PingPongResult>,
    /// The histograms by phase, per pair key (paced) or `<pair>-hot`.
    hists: BTreeMap<String, BTreeMap<String, hist::Hist>>,
}

/// (a) the transport floor: every pair's ping-pong at the loop's period, then the hot floor
/// (back to back, spinning) per transport.
fn run_pingpongs(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<PingPongs, ToolError> {
    let mut paced = BTreeMap::new();
    let mut hists = BTreeMap::new();
    for (i, pair) in plan.pairs.iter().enumerate() {
        progress(
            out,
            &format!(
                "[2/4] ping-pong {} ({}/{}) ...",
                pair.key(),
                i + 1,
                plan.pairs.len()
            ),
        );
        let r = pingpong::run_pair(plan, bins, *pair, plan.period, &pair.key(), dir)?;
        paced.insert(pair.key(), r.result);
        hists.insert(pair.key(), r.hists);
        check_stop(stop)?;
    }
    let mut hot = BTreeMap::new();
    for pair in plan.hot_pairs() {
        progress(
            out,
            &format!("[2/4] ping-pong {} hot (back to back) ...", pair.key()),
        );
        let tag = format!("{}-hot", pair.key());
        let r = pingpong::run_pair(plan, bins, pair, pingpong::HOT_INTERVAL, &tag, dir)?;
        hot.insert(pair.key(), r.result);
        hists.insert(tag, r.hists);
        check_stop(stop)?;
    }
    Ok(PingPongs { paced, hot, hists })
}

/// The payload sweep (issue 16).
fn run_payload_sweep(
    plan: &BenchPlan,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<(payload::PayloadSweep, payload::MemcpyFloor), ToolError> {
    progress(
        out,
        &format!(
            "[2/4] payload sweep: {} at {} ...",
            plan.payload.transports.join(", "),
            plan.payload
                .sizes
                .iter()
                .map(|s| curves::bytes_label(*s as f64))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    let swept = payload::run(&plan.payload)?;
    check_stop(stop)?;
    Ok(swept)
}

/// Prints a warning when a loop run stopped early.
fn warn_if_aborted(out: &mut dyn Write, run: &loops::LoopRun) {
    if let Some(a) = &run.aborted {
        progress(out, &format!("      WARNING: this run stopped early: {a}"));
    }
}

/// (b) the closed loops, interleaved: every pair once per round. Returns the runs by pair and
/// what the daemons were granted, merged (`None` with `--no-loops`).
fn run_closed_loops(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<(BTreeMap<String, loops::PairRuns>, Option<RtReport>), ToolError> {
    let mut loop_runs: BTreeMap<String, loops::PairRuns> = BTreeMap::new();
    let mut rt = None::<RtReport>;
    if plan.no_loops {
        return Ok((loop_runs, rt));
    }
    let config = loops::write_config(plan, dir)?;
    for round in 0..plan.rounds {
        for (i, pair) in plan.pairs.iter().enumerate() {
            progress(
                out,
                &format!(
                    "[3/4] loop {} round {}/{} ({}/{}) ...",
                    pair.key(),
                    round + 1,
                    plan.rounds,
                    i + 1,
                    plan.pairs.len()
                ),
            );
            let run = loops::run_one(
                plan,
                bins,
                &config,
                *pair,
                plan.period,
                &format!("loop/{}/round-{}", pair.key(), round + 1),
                dir,
                stop,
            )?;
            warn_if_aborted(out, &run);
            rt = Some(match rt {
                None => run.rt.clone(),
                Some(r) => r.merge(&run.rt),
            });
            loop_runs.entry(pair.key()).or_default().add(run);
            check_stop(stop)?;
        }
    }
    Ok((loop_runs, rt))
}

/// The RT matrix, interleaved as the loops are; bench.json's `rt_matrix`, by setting.
fn run_rt_matrix(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<BTreeMap<String, matrix::MatrixResult>, ToolError> {
    let mut matrix_runs: BTreeMap<&'static str, matrix::SettingRuns> = BTreeMap::new();
    if !plan.matrix.is_empty() {
        let configs: Vec<PathBuf> = plan
            .matrix
            .iter()
            .map(|m| m.write_config(plan, dir))
            .collect::<Result<_, _>>()?;
        for round in 0..plan.rounds {
            for (i, (setting, config)) in plan.matrix.iter().zip(&configs).enumerate() {
                progress(
                    out,
                    &format!(
                        "[3/4] RT matrix {} round {}/{} ({}/{}) ...",
                        setting.key,
                        round + 1,
                        plan.rounds,
                        i + 1,
                        plan.matrix.len()
                    ),
                );
                let machine = fuzzloop_rt::pm_qos::current_us();
                let run = loops::run_one(
                    plan,
                    bins,
                    config,
                    setting.pair(),
                    plan.period,
                    &format!("matrix/{}/round-{}", setting.key, round + 1),
                    dir,
                    stop,
                )?;
                warn_if_aborted(out, &run);
                let e = matrix_runs.entry(setting.key).or_default();
                e.machine_pm_qos_us.push(machine);
                e.rt = Some(match e.rt.take() {
                    None => run.rt.clone(),
                    Some(r) => r.merge(&run.rt),
                });
                e.runs.add(run);
                check_stop(stop)?;
            }
        }
    }
    Ok(plan
        .matrix
        .iter()
        .filter_map(|m| {
            matrix_runs
                .get(m.key)
                .map(|r| (m.key.to_string(), r.result(m, plan)))
        })
        .collect())
}

/// The rate sweep: the default loop at each `--sweep-period` (`None` without it).
fn run_rate_sweep(
    plan: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &fuzzloop_rt::shutdown::Shutdown,
    out: &mut dyn Write,
) -> Result<Option<Vec<SweepPoint>>, ToolError> {
    if plan.sweep.is_empty() {
        return Ok(None);
    }
    let config = loops::write_config(plan, dir)?;
    let mut points = Vec::new();
    for (i, period) in plan.sweep.iter().enumerate() {
        progress(
            out,
            &format!(
                "[4/4] sweep {} at T = {} ({}/{}) ...",
                Pair::DEFAULT.key(),
                format_duration(*period),
                i + 1,
                plan.sweep.len()
            ),
        );
        let run = loops::run_one(
            plan,
            bins,
            &config,
            Pair::DEFAULT,
            *period,
            &format!("sweep/{}", format_duration(*period)),
            dir,
            stop,
        )?;
        warn_if_aborted(out, &run);
        points.push(run.sweep_point(*period));
        check_stop(stop)?;
    }
    Ok(Some(points))
}

/// Writes bench.json, the HdrHistogram logs, bench.md and the plots into `dir`. Returns the
/// files written and bench.md's text.
fn write_files(
    plan: &BenchPlan,
    dir: &Path,
    report: &BenchReport,
    timer: &baseline::Baseline,
    pingpong_hists: &BTreeMap<String, BTreeMap<String, hist::Hist>>,
    loop_runs: &BTreeMap<String, loops::PairRuns>,
) -> Result<(Vec<PathBuf>, String), ToolError> {
    let mut files = Vec::new();
    let json_path = dir.join("bench.json");
    let json =
        serde_json::to_string_pretty(report).map_err(|e| ToolError::Daemon(e.to_string()))?;
    std::fs::write(&json_path, format!("{json}\n")).map_err(|e| ToolError::io(&json_path, e))?;
    files.push(json_path);
    let rounds = loop_runs
        .iter()
        .map(|(pair, runs)| (pair.clone(), runs.rounds()))
        .collect();
    files.extend(hist::write_logs(
        dir,
        &timer.hists,
        pingpong_hists,
        &rounds,
    )?);
    let mut md = table::markdown(report);
    if let Some(a) = &report.across_netns {
        md.push_str(&across::markdown(a));
    }
    let md_path = dir.join("bench.md");
    std::fs::write(&md_path, &md).map_err(|e| ToolError::io(&md_path, e))?;
    files.push(md_path);
    files.extend(write_plots(plan, dir, report, timer, loop_runs)?);
    Ok((files, md))
}

/// The plots: bench-percentiles.png, rt-matrix.png (when the matrix ran), payload-sweep.png
/// and system-size.png (when the cost table ran).
fn write_plots(
    plan: &BenchPlan,
    dir: &Path,
    report: &BenchReport,
    timer: &baseline::Baseline,
    loop_runs: &BTreeMap<String, loops::PairRuns>,
) -> Result<Vec<PathBuf>, ToolError> {
    let mut files = Vec::new();
    let curves: Vec<plot::Curve> = plan
        .pairs
        .iter()
        .filter_map(|p| {
            loop_runs.get(&p.key()).map(|r| plot::Curve {
                pair: *p,
                hist: r.hist("control_delay"),
            })
        })
        .collect();
    let png = plot::plot_percentiles(
        &dir.join("bench-percentiles.png"),
        &curves,
        timer.hists.get("wake"),
        &format!(
            "{} CPUs, kernel {}, T = {}, {} x {} per pair",
            report.machine.cpus,
            report.machine.kernel,
            format_duration(plan.period),
            plan.rounds,
            format_duration(plan.duration)
        ),
    )?;
    files.push(png);
    if !report.rt_matrix.is_empty() {
        files.push(matrix::plot(
            &dir.join("rt-matrix.png"),
            &report.rt_matrix,
            &format!(
                "{} CPUs, kernel {}, T = {}, {} x {} per setting",
                report.machine.cpus,
                report.machine.kernel,
                format_duration(plan.period),
                plan.rounds,
                format_duration(plan.duration)
            ),
        )?);
    }
    files.push(payload_plot(dir, report)?);
    if let Some(sr) = &report.system_size {
        files.push(size_plot(dir, report, sr)?);
    }
    Ok(files)
}

/// `payload-sweep.png`: one-way p50 (solid) and p99 (dashed) per transport against the size,
/// with the one-core copy in grey.
fn payload_plot(dir: &Path, r: &BenchReport) -> Result<PathBuf, ToolError> {
    let mut series = Vec::new();
    for (i, t) in payload::TRANSPORTS.iter().enumerate() {
        let Some(m) = r.payload_sweep.get(*t) else {
            continue;
        };
        for (q, dashed) in [("p50", false), ("p99", true)] {
            let points: Vec<(f64, f64)> = payload::SIZES
                .iter()
                .filter_map(|s| {
                    let o = m.get(&payload::key(*s))?.one_way.as_ref()?;
                    let v = if dashed { o.p99 } else { o.p50 };
                    Some((*s as f64, v as f64 / 1e3))
                })
                .collect();
            series.push(curves::Series {
                name: format!("{t} {q}"),
                color: curves::PALETTE[i],
                dashed,
                points,
            });
        }
    }
    series.push(curves::Series {
        name: "memcpy p50 (one core copies the bytes)".into(),
        color: curves::PALETTE[3],
        dashed: false,
        points: payload::SIZES
            .iter()
            .filter_map(|s| {
                let p = r.payload_memcpy.get(&payload::key(*s))?;
                Some((*s as f64, p.p50 as f64 / 1e3))
            })
            .collect(),
    });
    Ok(curves::plot_loglog(
        &dir.join("payload-sweep.png"),
        &format!(
            "fuzzloop bench: one-way time against the payload (payload complete → last byte read)  —  {} CPUs, kernel {}",
            r.machine.cpus, r.machine.kernel
        ),
        "payload (log scale; the points are 64 B, 4 KiB, 64 KiB, 1 MiB, 4 MiB)",
        "one-way (µs, log scale)",
        &series,
        &|v| curves::bytes_tick(*v),
    )?)
}

/// `system-size.png`: the virtual loop's median step (the thread's CPU clock) against n, per
/// order m and method (the last FLS reading every x̂).
fn size_plot(dir: &Path, r: &BenchReport, sr: &size::SizeReport) -> Result<PathBuf, ToolError> {
    let mut series = Vec::new();
    for (mi, m) in [2usize, 3, 4].into_iter().enumerate() {
        for (method, dashed) in [("rosenbrock", false), ("semi-implicit", true)] {
            let points: Vec<(f64, f64)> = [1usize, 2, 4, 8]
                .into_iter()
                .filter_map(|n| {
                    let key = format!(
                        "{}/{method}",
                        fuzzloop_controller::chain::ChainSize::new(n, m).key()
                    );
                    let c = sr.points.get(&key)?.compute_cpu.as_ref()?;
                    Some((n as f64, c.p50 as f64 / 1e3)).filter(|p| p.1 > 0.0)
                })
                .collect();
            if !points.is_empty() {
                series.push(curves::Series {
                    name: format!("m = {m}, {method}"),
                    color: curves::PALETTE[mi],
                    dashed,
                    points,
                });
            }
        }
    }
    Ok(curves::plot_loglog(
        &dir.join("system-size.png"),
        &format!(
            "fuzzloop bench: Controller::step median, CPU clock (virtual loop, T = 1 ms), n chains of m integrators  —  {} CPUs",
            r.machine.cpus
        ),
        "subsystems n (log scale)",
        "step (µs, log scale)",
        &series,
        &|v| format!("{v:.0}"),
    )?)
}

fn check_stop(stop: &fuzzloop_rt::shutdown::Shutdown) -> Result<(), ToolError> {
    if stop.requested() {
        Err(ToolError::Daemon(
            "fuzzloop bench: interrupted; the files of the parts that finished are in the output \
             directory, bench.json is not written"
                .into(),
        ))
    } else {
        Ok(())
    }
}

/// `fuzzloop-bench-peer`: runs one process of the benchmark.
pub fn run_peer(args: &BenchPeerArgs) -> Result<(), ToolError> {
    peer::run(args)
}

/// A latency in ns as µs with a precision that suits its size.
pub fn us(ns: u64) -> String {
    let v = ns as f64 / 1e3;
    if v < 10.0 {
        format!("{v:.2}")
    } else if v < 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

/// The directory part of `p` relative to `base`, for bench.json.
pub(crate) fn relative(p: &Path, base: &Path) -> String {
    p.strip_prefix(base).unwrap_or(p).display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(args: &[&str]) -> Result<BenchPlan, ToolError> {
        #[derive(clap::Parser)]
        struct T {
            #[command(flatten)]
            b: BenchArgs,
        }
        let t = <T as clap::Parser>::try_parse_from(
            std::iter::once("bench").chain(args.iter().copied()),
        )
        .map_err(|e| ToolError::Usage(e.to_string()))?;
        BenchPlan::new(&t.b)
    }

    #[test]
    fn the_default_full_run_fits_in_thirteen_minutes_and_quick_in_45_s() {
        let p = plan(&[]).unwrap();
        assert_eq!(p.pairs.len(), 12);
        assert_eq!(p.pairs[0].key(), "iceoryx2-spin");
        assert_eq!(p.pairs[8].key(), "uds-blocking");
        assert_eq!(p.pairs[11].key(), "zenoh-blocking");
        let total: f64 = p.estimate_s().iter().sum();
        // Ten minutes before issue 16; its cost table adds about two and a half.
        assert!(total <= 13.0 * 60.0, "{total} s");
        assert!(p.size.is_some(), "the full bench writes the cost table");
        let q = plan(&["--quick"]).unwrap();
        let total: f64 = q.estimate_s().iter().sum();
        assert!(total <= 45.0, "{total} s");
        assert!(q.size.is_none(), "--quick writes no cost table");
        assert_eq!(q.payload.sizes.len(), 5);
        assert!(plan(&["--no-size"]).unwrap().size.is_none());
    }

    #[test]
    fn flags_are_parsed_and_checked() {
        let p = plan(&[
            "--transports",
            "udp,iceoryx2",
            "--waits",
            "blocking",
            "--cores",
            "1,0",
            "--period",
            "500us",
            "--sweep-period",
            "2ms,100us",
            "--rt",
        ])
        .unwrap();
        let keys: Vec<String> = p.pairs.iter().map(Pair::key).collect();
        assert_eq!(keys, ["udp-blocking", "iceoryx2-blocking"]);
        assert_eq!(p.cores, [1, 0]);
        assert_eq!(p.period, Duration::from_micros(500));
        assert_eq!(
            p.sweep,
            [Duration::from_millis(2), Duration::from_micros(100)]
        );
        assert_eq!(p.fifo(), Some(RT_PRIORITY));
        assert!(plan(&["--transports", "tcp"]).is_err());
        assert!(plan(&["--cores", "0,0"]).is_err());
        assert!(plan(&["--cores", "0"]).is_err());
        assert!(plan(&["--cores", "0,99"]).is_err());
        assert!(plan(&["--period", "1"]).is_err(), "a bare number");
        assert!(plan(&["--duration", "5ms"]).is_err());
        assert!(plan(&["--spin-window", "2ms"]).is_err());
        assert!(plan(&["--rounds", "0"]).is_err());
    }

    #[test]
    fn pairs_name_themselves_as_bench_json_does() {
        let p = Pair {
            transport: TransportKind::Udp,
            wait: WaitStrategy::Blocking,
        };
        assert_eq!(p.key(), "udp-blocking");
        assert_eq!(p.iceoryx2_same_wait().key(), "iceoryx2-blocking");
        assert_eq!(Pair::DEFAULT.key(), "iceoryx2-predict");
        assert_eq!(human_s(35.2), "35 s");
        assert_eq!(human_s(260.0), "4 min 20 s");
    }
}
