//! The cost of the law as the system grows (issue 16): `Controller::step` for n chains of m
//! integrators (`fuzzloop_controller::chain`, the paper's FLS layout), n ∈ {1, 2, 4, 8},
//! m ∈ {2, 3, 4}, with both discretizations where the stiffness check allows semi-implicit.
//!
//! For each size and method:
//!
//! - **the virtual loop**: the controller and the generated plant in this process, in lockstep at
//!   T = 1 ms (no IPC, no clock but the one reading each step's cost), on the controller's core:
//!   the compute time of every step (p50, p99, max), on `CLOCK_MONOTONIC` (`compute`, what a loop
//!   sees, other processes' preemptions included) and on the thread's CPU clock (`compute_cpu`,
//!   the law's own work), and whether the loop stayed bounded. A loop that leaves its bound is
//!   reset there, controller and plant, and goes on (`resets` counts it): a guard, none does with
//!   the generated designs since the m = 4 chains have their own (`chain::design`);
//! - **the shortest period** of the grid 20 µs … 50 ms at which the same virtual loop, run at that
//!   period, keeps its compute p99 ≤ 25 % of T (and is allowed and bounded there);
//! - **the real loop** (the full bench only): `fuzzloop run` of the generated config at 1 ms and at
//!   500 µs over iceoryx2 with the full-spin waits (`spin`, spin window = T, as the RT matrix's
//!   `full-spin`), a short run per point: its late commands.
//!
//! Then [`fit`] gives the measured growth: the log-log slope of the median in n at each (m, method)
//! and the factor per order m at each (n, method), to check against the O(·) that follows from the
//! law's structure (docs/system-size.md). criterion's medians of the same configs come from
//! `cargo bench -p fuzzloop-controller --bench system_size`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use fuzzloop_controller::chain::{ChainSize, LastInputs, chain_config};
use fuzzloop_controller::config::build_params;
use fuzzloop_law::Controller;
use fuzzloop_plant::config::build_plant;
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_rt::shutdown::Shutdown;
use hdrhistogram::Histogram;
use serde::Serialize;

use super::{BenchPlan, Binaries, Pair};
use crate::error::ToolError;

/// The methods, as config values.
pub const METHODS: [&str; 2] = ["semi-implicit", "rosenbrock"];
/// The grid the shortest period is searched on.
pub const PERIOD_GRID_US: [u64; 11] = [
    20, 50, 100, 200, 500, 1_000, 2_000, 5_000, 10_000, 20_000, 50_000,
];
/// The real loop's periods.
pub const REAL_PERIODS_US: [u64; 2] = [1_000, 500];
/// The share of T the compute p99 may take.
pub const BUDGET: f64 = 0.25;

/// The sizes of the table: n ∈ {1, 2, 4, 8} × m ∈ {2, 3, 4}, the last FLS reading every x̂,
/// then n = 8 with the last FLS reading its own subsystem only (virtual loop only).
pub fn sizes() -> Vec<ChainSize> {
    let mut v: Vec<ChainSize> = [1, 2, 4, 8]
        .into_iter()
        .flat_map(|n| [2, 3, 4].into_iter().map(move |m| ChainSize::new(n, m)))
        .collect();
    for m in [2, 3, 4] {
        v.push(ChainSize {
            n: 8,
            m,
            last: LastInputs::Own,
        });
    }
    v
}

/// How the cost table is measured.
#[derive(Debug, Clone)]
pub struct SizePlan {
    /// The sizes.
    pub sizes: Vec<ChainSize>,
    /// Ticks of each virtual loop at 1 ms.
    pub ticks: u64,
    /// Ticks of each virtual loop of the period search.
    pub search_ticks: u64,
    /// The controller's core (the virtual loops run there).
    pub core: usize,
    /// Each real loop's length; `None`: no real loops.
    pub real: Option<Duration>,
}

impl SizePlan {
    /// The full bench's plan: 3000 ticks per virtual loop, 2 s real loops.
    pub fn full(core: usize) -> Self {
        SizePlan {
            sizes: sizes(),
            ticks: 3_000,
            search_ticks: 1_000,
            core,
            real: Some(Duration::from_secs(2)),
        }
    }

    /// A rough estimate of the real loops' share, seconds.
    pub fn estimate_s(&self) -> f64 {
        // Each virtual loop at most MAX_WALL, its period search up to four shorter ones.
        let virt = self.sizes.len() as f64 * 2.0 * 2.5;
        let real = self.real.map_or(0.0, |d| {
            let with_real = self
                .sizes
                .iter()
                .filter(|s| s.last == LastInputs::All)
                .count() as f64;
            // Semi-implicit is refused for most orders above 2: about 1.3 methods per size.
            with_real * 1.3 * REAL_PERIODS_US.len() as f64 * (d.as_secs_f64() + 0.8)
        });
        virt + real
    }
}

/// One real loop of the table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RealPoint {
    /// The period.
    pub period_s: f64,
    /// Late commands.
    pub late_commands: u64,
    /// Ticks.
    pub ticks: u64,
    /// late_commands / ticks, %.
    pub late_pct: f64,
    /// The controller's compute in that loop (ns).
    pub compute: Percentiles,
    /// Its directory, relative to --out.
    pub run: String,
    /// The run stopped early, with the reason.
    pub aborted: Option<String>,
}

/// One size and method of `system_size` in bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SizePoint {
    /// Subsystems.
    pub n: usize,
    /// The order of each.
    pub m: usize,
    /// `all` (the last FLS reads every x̂) or `own`.
    pub last_fls_inputs: String,
    /// The controller's state size n_c.
    pub states: usize,
    /// The method.
    pub method: String,
    /// `Controller::new` refused the method at T = 1 ms (the stiffness check), with its reason.
    pub refused: Option<String>,
    /// The virtual loop's compute time per step at T = 1 ms (ns, `CLOCK_MONOTONIC`); `null` when
    /// refused.
    pub compute: Option<Percentiles>,
    /// The same steps on the thread's CPU clock (ns): without the time other work preempted it.
    pub compute_cpu: Option<Percentiles>,
    /// The virtual loop stayed bounded (every step succeeded, every state within ±1e6).
    pub bounded: bool,
    /// How many times the virtual loop left its bound and was reset.
    pub resets: u64,
    /// The shortest period of the grid at which compute p99 ≤ 25 % of T, s.
    pub min_period_s: Option<f64>,
    /// The real loop at 1 ms and 500 µs, full spin, keyed `1ms`, `500us`.
    pub real: BTreeMap<String, RealPoint>,
}

impl SizePoint {
    fn size(&self) -> ChainSize {
        ChainSize {
            n: self.n,
            m: self.m,
            last: if self.last_fls_inputs == "own" {
                LastInputs::Own
            } else {
                LastInputs::All
            },
        }
    }
}

/// A measured growth figure.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Growth {
    /// What it is (`slope in n, m = 3, rosenbrock, n 4..8`).
    pub what: String,
    /// The figure: a log-log slope (the exponent b of t ∝ n^b) or a factor per order.
    pub value: f64,
}

/// `system_size` of bench.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SizeReport {
    /// Keyed `<size>/<method>` (`n4-m3/rosenbrock`).
    pub points: BTreeMap<String, SizePoint>,
    /// The measured growth ([`fit`]).
    pub growth: Vec<Growth>,
}

fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds")
}

/// The config text of `size` with `method` at `period`.
fn config_text(size: ChainSize, period: Duration, method: &str) -> String {
    chain_config(size, &format_duration(period), "2s", method)
}

/// The outcome of one virtual loop.
#[derive(Debug, Clone)]
pub struct Virtual {
    /// Compute per step, ns (`CLOCK_MONOTONIC`).
    pub compute: Percentiles,
    /// Compute per step, ns (the thread's CPU clock).
    pub compute_cpu: Percentiles,
    /// Every step succeeded and the state stayed within the bound.
    pub bounded: bool,
    /// Resets after leaving the bound.
    pub resets: u64,
}

/// This thread's CPU time, ns (`CLOCK_THREAD_CPUTIME_ID`).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The longest a virtual loop runs once it has [`MIN_TICKS`] steps: a dear size (n = 8, m = 4
/// takes ~17 ms a step) is measured over fewer ticks, and its `count` says how many.
pub const MAX_WALL: Duration = Duration::from_secs(2);
/// The fewest steps of a virtual loop.
pub const MIN_TICKS: u64 = 50;

/// Runs `size` with `method` in a virtual loop of `ticks` at `period` (or [`MAX_WALL`], whichever
/// ends first, after at least [`MIN_TICKS`]): `Err(reason)` when the controller refuses the method
/// there.
pub fn virtual_loop(
    size: ChainSize,
    method: &str,
    period: Duration,
    ticks: u64,
) -> Result<Result<Virtual, String>, ToolError> {
    let text = config_text(size, period, method);
    let f = crate::sim::FullConfig::from_toml(&text)?;
    let p = build_params(&f.controller, &f.reference)?;
    let t_s = period.as_secs_f64();
    let mut ctl = match Controller::new(&p, t_s) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e.to_string())),
    };
    let mut sim = build_plant(&f.plant)?;
    let n = ctl.n();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let clock = MonotonicClock;
    let (mut h, mut hc) = (new_hist(), new_hist());
    let mut resets = 0;
    let mut t0_tick = 0;
    let wall0 = clock.now_ns();
    for k in 0..ticks {
        if k >= MIN_TICKS && clock.now_ns() - wall0 > MAX_WALL.as_nanos() as u64 {
            break;
        }
        let t = (k - t0_tick) as f64 * t_s;
        sim.output(&mut y);
        let c0 = thread_cpu_ns();
        let t0 = clock.now_ns();
        let r = ctl.step(t, &y, &mut v);
        let t1 = clock.now_ns();
        let c1 = thread_cpu_ns();
        if r.is_ok() {
            let _ = h.record((t1 - t0).max(1));
            let _ = hc.record(c1.saturating_sub(c0).max(1));
        }
        let within = sim
            .state()
            .iter()
            .chain(ctl.state())
            .all(|x| x.is_finite() && x.abs() < 1e6);
        if r.is_err() || !within {
            // Outside the timed step: start again from the initial state.
            resets += 1;
            ctl.reset();
            sim = build_plant(&f.plant)?;
            t0_tick = k + 1;
            continue;
        }
        sim.advance(t, t_s, &v, &mut u);
    }
    Ok(Ok(Virtual {
        compute: Percentiles::from_histogram(&h),
        compute_cpu: Percentiles::from_histogram(&hc),
        bounded: resets == 0,
        resets,
    }))
}

/// The shortest period of [`PERIOD_GRID_US`] at which the virtual loop is allowed, bounded and
/// keeps its compute p99 ≤ [`BUDGET`]·T. The search starts at the first grid period of at least
/// twice `p99_ns` (the cost at 1 ms) and tries at most four.
pub fn min_period(
    size: ChainSize,
    method: &str,
    p99_ns: u64,
    ticks: u64,
) -> Result<Option<Duration>, ToolError> {
    let mut tried = 0;
    for us in PERIOD_GRID_US {
        let period = Duration::from_micros(us);
        if (period.as_nanos() as f64) < 2.0 * p99_ns as f64 {
            continue;
        }
        if tried == 4 {
            break;
        }
        tried += 1;
        if let Ok(v) = virtual_loop(size, method, period, ticks)?
            && v.bounded
            && v.compute.p99 as f64 <= BUDGET * period.as_nanos() as f64
        {
            return Ok(Some(period));
        }
    }
    Ok(None)
}

/// Runs the whole table (virtual loops on `plan.core`, then the real loops), with progress.
pub fn run(
    sp: &SizePlan,
    bench: &BenchPlan,
    bins: &Binaries,
    dir: &Path,
    stop: &Shutdown,
    progress: &mut dyn FnMut(&str),
) -> Result<SizeReport, ToolError> {
    let mut points = BTreeMap::new();
    for (i, &size) in sp.sizes.iter().enumerate() {
        for method in METHODS {
            progress(&format!(
                "[size] {}/{method} virtual loop ({}/{}) ...",
                size.key(),
                i + 1,
                sp.sizes.len()
            ));
            let point = virtual_point(sp, size, method)?;
            if stop.requested() {
                return Err(ToolError::Daemon("fuzzloop bench: interrupted".into()));
            }
            points.insert(format!("{}/{method}", size.key()), point);
        }
    }
    if let Some(duration) = sp.real {
        let keys: Vec<String> = points
            .iter()
            .filter(|(_, p)| p.refused.is_none() && p.bounded && p.last_fls_inputs == "all")
            .map(|(k, _)| k.clone())
            .collect();
        let real = RealLoop {
            bench,
            bins,
            dir,
            stop,
            duration,
        };
        for (i, k) in keys.iter().enumerate() {
            let (size, method) = {
                let p = &points[k];
                (p.size(), p.method.clone())
            };
            for us in REAL_PERIODS_US {
                let period = Duration::from_micros(us);
                progress(&format!(
                    "[size] {k} real loop at T = {} ({}/{}) ...",
                    format_duration(period),
                    i + 1,
                    keys.len()
                ));
                let point = real.point(size, &method, period, progress)?;
                if let Some(p) = points.get_mut(k) {
                    p.real.insert(format_duration(period), point);
                }
                if stop.requested() {
                    return Err(ToolError::Daemon("fuzzloop bench: interrupted".into()));
                }
            }
        }
    }
    let growth = fit(&points);
    Ok(SizeReport { points, growth })
}

/// One size and method in the virtual loop at 1 ms, with its shortest period, measured on the
/// controller's core in a thread of its own (the caller stays unpinned).
fn virtual_point(sp: &SizePlan, size: ChainSize, method: &str) -> Result<SizePoint, ToolError> {
    let core = sp.core;
    let (ticks, search) = (sp.ticks, sp.search_ticks);
    let measured = std::thread::scope(|s| {
        s.spawn(move || -> Result<_, ToolError> {
            let _ = fuzzloop_rt::affinity::pin_to_core(core);
            let v = virtual_loop(size, method, Duration::from_millis(1), ticks)?;
            let min = match &v {
                Ok(v) if v.bounded => min_period(size, method, v.compute.p99, search)?,
                _ => None,
            };
            Ok((v, min))
        })
        .join()
        .map_err(|_| ToolError::Daemon("bench: a virtual loop panicked".into()))
    })??;
    let (v, min) = measured;
    let mut point = SizePoint {
        n: size.n,
        m: size.m,
        last_fls_inputs: match size.last {
            LastInputs::All => "all".into(),
            LastInputs::Own => "own".into(),
        },
        states: size.states(),
        method: method.into(),
        refused: None,
        compute: None,
        compute_cpu: None,
        bounded: false,
        resets: 0,
        min_period_s: min.map(|d| d.as_secs_f64()),
        real: BTreeMap::new(),
    };
    match v {
        Err(reason) => point.refused = Some(reason),
        Ok(v) => {
            point.compute = Some(v.compute);
            point.compute_cpu = Some(v.compute_cpu);
            point.bounded = v.bounded;
            point.resets = v.resets;
        }
    }
    Ok(point)
}

/// What a real loop of the table runs with: the bench's plan and binaries, its output
/// directory, the stop flag and each run's length.
struct RealLoop<'a> {
    /// The bench's plan.
    bench: &'a BenchPlan,
    /// The daemons.
    bins: &'a Binaries,
    /// The bench's output directory.
    dir: &'a Path,
    /// Ctrl-C.
    stop: &'a Shutdown,
    /// Each run's length.
    duration: Duration,
}

impl RealLoop<'_> {
    /// One size and method in a real loop at `period` with full spin (its generated config
    /// written into the output directory).
    fn point(
        &self,
        size: ChainSize,
        method: &str,
        period: Duration,
        progress: &mut dyn FnMut(&str),
    ) -> Result<RealPoint, ToolError> {
        let text = config_text(size, period, method);
        let name = format!(
            "size-config-{}-{method}-{}.toml",
            size.key(),
            format_duration(period)
        );
        let config = super::loops::write_config_text(
            self.bench,
            self.dir,
            &name,
            &format!("the generated {}", size.key()),
            &text,
            &[
                ("wait", "spin".into()),
                ("spin_window", format_duration(period).into()),
                ("pm_qos_us", "off".into()),
                ("timer_slack", "1ns".into()),
            ],
            &[],
        )?;
        let rel = format!("size/{}-{method}/{}", size.key(), format_duration(period));
        let run = super::loops::run_one_for(
            self.bench,
            self.bins,
            &config,
            Pair {
                wait: fuzzloop_rt::config::WaitStrategy::Spin,
                ..Pair::DEFAULT
            },
            period,
            self.duration,
            &rel,
            self.dir,
            self.stop,
        )?;
        if let Some(a) = &run.aborted {
            progress(&format!("      WARNING: this run stopped early: {a}"));
        }
        let compute = run
            .hists
            .get("compute")
            .map(super::hist::percentiles)
            .unwrap_or_default();
        Ok(RealPoint {
            period_s: period.as_secs_f64(),
            late_commands: run.late_commands,
            ticks: run.ticks,
            late_pct: if run.ticks > 0 {
                100.0 * run.late_commands as f64 / run.ticks as f64
            } else {
                0.0
            },
            compute,
            run: run.rel.clone(),
            aborted: run.aborted.clone(),
        })
    }
}

/// The least-squares slope of log y against log x.
pub fn loglog_slope(pts: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = pts
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let k = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / k;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / k;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The measured growth of the median compute on the thread's CPU clock (the law's own work):
/// for each (m, method) the log-log slope in n over all n and over the last two (n = 4, 8: the
/// asymptotic regime), and for each (n, method) the mean factor per order from m = 2 to 4. Only
/// sizes with the last FLS reading every x̂; loops that were reset count (their steps run the
/// same operations).
pub fn fit(points: &BTreeMap<String, SizePoint>) -> Vec<Growth> {
    let p50 = |n: usize, m: usize, method: &str| -> Option<f64> {
        let p = points.get(&format!("{}/{method}", ChainSize::new(n, m).key()))?;
        Some(p.compute_cpu.as_ref()?.p50 as f64).filter(|v| *v > 0.0)
    };
    let mut out = Vec::new();
    for method in METHODS {
        for m in [2, 3, 4] {
            let pts: Vec<(f64, f64)> = [1, 2, 4, 8]
                .into_iter()
                .filter_map(|n| p50(n, m, method).map(|t| (n as f64, t)))
                .collect();
            if pts.len() >= 3
                && let Some(b) = loglog_slope(&pts)
            {
                out.push(Growth {
                    what: format!("slope in n, m = {m}, {method}, n 1..8"),
                    value: b,
                });
            }
            if let (Some(a), Some(b)) = (p50(4, m, method), p50(8, m, method)) {
                out.push(Growth {
                    what: format!("slope in n, m = {m}, {method}, n 4..8"),
                    value: (b / a).ln() / 2f64.ln(),
                });
            }
        }
        for n in [1, 2, 4, 8] {
            if let (Some(a), Some(b)) = (p50(n, 2, method), p50(n, 4, method)) {
                out.push(Growth {
                    what: format!("factor per order m, n = {n}, {method}, m 2..4"),
                    value: (b / a).sqrt(),
                });
            }
        }
    }
    out.extend(model_fit(&p50));
    out
}

/// Dual64 evaluations of one subsystem's law in one Rosenbrock step: one per Jacobian column for
/// each subsystem the column moves: θ and ε̂ columns (n(R·m + 1)) move their own subsystem, x̂
/// columns (n·m) every subsystem whose last FLS reads them, all n here.
pub fn evaluations(n: usize, m: usize) -> f64 {
    let r = fuzzloop_controller::chain::RULES;
    (n * (r * m + 1) + n * n * m) as f64
}

/// The model fits (docs/payload-and-size.md): Rosenbrock t = a_m·E(n, m) + b·n_c³ (a_m: one Dual64
/// evaluation of an order-m subsystem, E: [`evaluations`], n_c³: the dense LU), semi-implicit
/// (m = 2) t = a·n + c·R·m·n² (the chain per subsystem, the last FLS's n·m inputs per subsystem),
/// by least squares on relative error. Reports the coefficients (µs) and the smallest and
/// largest measured / model ratio.
fn model_fit(p50: &dyn Fn(usize, usize, &str) -> Option<f64>) -> Vec<Growth> {
    use nalgebra::{DMatrix, DVector};
    let r = fuzzloop_controller::chain::RULES as f64;
    let mut out = Vec::new();
    let mut fit = |method: &str,
                   names: &[&str],
                   pts: &[(usize, usize)],
                   feat: &dyn Fn(usize, usize) -> Vec<f64>| {
        let rows: Vec<(Vec<f64>, f64)> = pts
            .iter()
            .filter_map(|&(n, m)| p50(n, m, method).map(|t| (feat(n, m), t / 1e3)))
            .collect();
        if rows.len() <= names.len() {
            return;
        }
        let a = DMatrix::from_fn(rows.len(), names.len(), |i, j| rows[i].0[j] / rows[i].1);
        let b = DVector::from_element(rows.len(), 1.0);
        let Ok(x) = a.svd(true, true).solve(&b, 1e-15) else {
            return;
        };
        for (j, name) in names.iter().enumerate() {
            out.push(Growth {
                what: format!("model {method}: {name}, µs"),
                value: x[j],
            });
        }
        let ratios: Vec<f64> = rows
            .iter()
            .map(|(f, t)| t / f.iter().zip(x.iter()).map(|(a, b)| a * b).sum::<f64>())
            .collect();
        let (lo, hi) = ratios
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
        out.push(Growth {
            what: format!(
                "model {method}: smallest measured / model over {} sizes",
                rows.len()
            ),
            value: lo,
        });
        out.push(Growth {
            what: format!(
                "model {method}: largest measured / model over {} sizes",
                rows.len()
            ),
            value: hi,
        });
    };
    let all: Vec<(usize, usize)> = [1, 2, 4, 8]
        .into_iter()
        .flat_map(|n| [2, 3, 4].into_iter().map(move |m| (n, m)))
        .collect();
    fit(
        "rosenbrock",
        &[
            "a_2 per evaluation",
            "a_3 per evaluation",
            "a_4 per evaluation",
            "b per n_c^3",
        ],
        &all,
        &|n, m| {
            let e = evaluations(n, m);
            let nc = ChainSize::new(n, m).states() as f64;
            vec![
                if m == 2 { e } else { 0.0 },
                if m == 3 { e } else { 0.0 },
                if m == 4 { e } else { 0.0 },
                nc * nc * nc,
            ]
        },
    );
    let m2: Vec<(usize, usize)> = [1, 2, 4, 8].into_iter().map(|n| (n, 2)).collect();
    fit(
        "semi-implicit",
        &["a per subsystem", "c per R·m·n^2"],
        &m2,
        &|n, m| vec![n as f64, r * (m * n * n) as f64],
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slope_is_the_exponent_of_a_power_law() {
        let pts: Vec<(f64, f64)> = [1.0, 2.0, 4.0, 8.0]
            .iter()
            .map(|&n| (n, 3.0 * n * n))
            .collect();
        assert!((loglog_slope(&pts).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(loglog_slope(&pts[..1]), None);
    }

    #[test]
    fn the_virtual_loop_measures_a_small_chain_and_finds_its_period() {
        let size = ChainSize::new(1, 2);
        let v = virtual_loop(size, "rosenbrock", Duration::from_millis(1), 200)
            .unwrap()
            .unwrap();
        assert!(v.bounded);
        assert_eq!(
            (v.compute.count, v.compute_cpu.count, v.resets),
            (200, 200, 0)
        );
        // An m = 4 chain with its own design (`chain::design`) stays bounded: no reset.
        let v4 = virtual_loop(
            ChainSize::new(1, 4),
            "rosenbrock",
            Duration::from_millis(1),
            20,
        )
        .unwrap()
        .unwrap();
        assert!(v4.bounded && v4.resets == 0, "{v4:?}");
        assert_eq!(v4.compute.count, 20);
        let t = min_period(size, "rosenbrock", v.compute.p99, 200).unwrap();
        let t = t.expect("n = 1, m = 2 holds some period of the grid");
        assert!(PERIOD_GRID_US.contains(&(t.as_micros() as u64)));
    }

    #[test]
    fn the_fit_reads_the_median_of_each_size() {
        let mut points = BTreeMap::new();
        for n in [1usize, 2, 4, 8] {
            for m in [2usize, 4] {
                let s = ChainSize::new(n, m);
                points.insert(
                    format!("{}/rosenbrock", s.key()),
                    SizePoint {
                        n,
                        m,
                        last_fls_inputs: "all".into(),
                        states: s.states(),
                        method: "rosenbrock".into(),
                        refused: None,
                        compute: None,
                        compute_cpu: Some(Percentiles {
                            p50: (100 * n.pow(3) * 9usize.pow(m as u32 - 2)) as u64,
                            ..Default::default()
                        }),
                        bounded: true,
                        resets: 0,
                        min_period_s: None,
                        real: BTreeMap::new(),
                    },
                );
            }
        }
        let g = fit(&points);
        let get = |w: &str| g.iter().find(|x| x.what == w).map(|x| x.value).unwrap();
        assert!((get("slope in n, m = 2, rosenbrock, n 1..8") - 3.0).abs() < 1e-9);
        assert!((get("slope in n, m = 4, rosenbrock, n 4..8") - 3.0).abs() < 1e-9);
        assert!((get("factor per order m, n = 2, rosenbrock, m 2..4") - 9.0).abs() < 1e-9);
        // The model is fitted too (8 sizes for its four terms; a_3 has no size).
        assert!(
            g.iter()
                .any(|x| x.what.starts_with("model rosenbrock: largest"))
        );
    }

    #[test]
    fn the_model_fit_recovers_its_own_coefficients() {
        let truth = |n: usize, m: usize| {
            let nc = ChainSize::new(n, m).states() as f64;
            let a = [2.0, 8.0, 36.0][m - 2];
            1e3 * (a * evaluations(n, m) + 2e-4 * nc * nc * nc)
        };
        let g = model_fit(&|n, m, method| (method == "rosenbrock").then(|| truth(n, m)));
        let get = |w: &str| g.iter().find(|x| x.what == w).map(|x| x.value).unwrap();
        assert!((get("model rosenbrock: a_3 per evaluation, µs") - 8.0).abs() < 1e-6);
        assert!((get("model rosenbrock: b per n_c^3, µs") - 2e-4).abs() < 1e-9);
        assert!(
            (get("model rosenbrock: largest measured / model over 12 sizes") - 1.0).abs() < 1e-9
        );
    }
}
