//! The RT matrix: the default loop (`iceoryx2-predict`, Example 1) under each RT setting, singly
//! and combined, beside fixed spin windows and full spin, so that the default can be chosen from
//! what each setting costs (CPU) and buys (late commands, control-delay p99).
//!
//! Each setting is a `[loop]` edit of the bench's config (`bench-config-<setting>.toml`), run as
//! the closed loops are ([`super::loops::run_one`]), `--rounds` times, interleaved. bench.json's
//! `rt_matrix` is keyed by setting and has the loop fields ([`super::LoopResult`]) with the
//! setting itself and what the daemons were granted. `rt-matrix.png` ([`plot`]) draws late
//! commands and the control-delay p99 against the CPU of both daemons.
//!
//! Settings (`--quick` runs the four marked *):
//!
//! | key | wait | spin window | PM QoS | FIFO | mlockall | timer slack |
//! |---|---|---|---|---|---|---|
//! | `pmqos-off` * | predict | 50 µs | off | – | – | 1 ns |
//! | `pmqos-0` * (the default) | predict | 50 µs | 0 | – | – | 1 ns |
//! | `fifo` | predict | 50 µs | off | 80 | – | 1 ns |
//! | `mlockall` | predict | 50 µs | off | – | yes | 1 ns |
//! | `slack-50us` | predict | 50 µs | off | – | – | 50 µs (the kernel's) |
//! | `fifo+mlockall` | predict | 50 µs | off | 80 | yes | 1 ns |
//! | `pmqos-0+fifo` | predict | 50 µs | 0 | 80 | – | 1 ns |
//! | `pmqos-0+mlockall` | predict | 50 µs | 0 | – | yes | 1 ns |
//! | `pmqos-0+fifo+mlockall` * | predict | 50 µs | 0 | 80 | yes | 1 ns |
//! | `window-150us`, `window-300us` | predict | 150, 300 µs | off | – | – | 1 ns |
//! | `full-spin` * | spin | T | off | – | – | 1 ns |
//!
//! The 50 µs window without PM QoS is `pmqos-off`. The spin windows and full spin run without PM
//! QoS: they are the other way to keep a vCPU from halting, by spinning on it.
//!
//! PM QoS is machine-wide: another process holding `/dev/cpu_dma_latency` (another bench,
//! cyclictest) turns `off` into on. Each entry records the machine's bound read just before each
//! of its runs (`machine_pm_qos_us`, 2 000 000 000 = no request).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fuzzloop_rt::affinity::RtReport;
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::duration::format_duration;
use fuzzloop_rt::pm_qos::PmQos;
use plotters::prelude::*;
use serde::Serialize;

use super::loops::PairRuns;
use super::{BenchPlan, LoopResult, Pair, RT_PRIORITY};
use crate::error::ToolError;
use crate::runner::plot::PlotError;

/// One setting of the matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// bench.json's key.
    pub key: &'static str,
    /// `loop.wait`.
    pub wait: WaitStrategy,
    /// `loop.spin_window`; `None`: the bench's (`--spin-window`), `Some(ZERO)`: the period.
    pub window: Option<Duration>,
    /// `loop.pm_qos_us`.
    pub pm_qos: PmQos,
    /// `loop.fifo_priority` = [`RT_PRIORITY`].
    pub fifo: bool,
    /// `loop.mlockall`.
    pub mlockall: bool,
    /// `loop.timer_slack`.
    pub slack: Duration,
}

/// The default setting's key: what the daemons do with no RT keys in `[loop]`.
pub const DEFAULT_KEY: &str = "pmqos-0";
/// The full-spin setting's key.
pub const FULL_SPIN_KEY: &str = "full-spin";

/// The settings run, in order (module docs).
pub fn settings(quick: bool) -> Vec<Setting> {
    let base = Setting {
        key: "pmqos-off",
        wait: WaitStrategy::Predict,
        window: None,
        pm_qos: PmQos::Off,
        fifo: false,
        mlockall: false,
        slack: Duration::from_nanos(1),
    };
    let s = |key, f: &dyn Fn(&mut Setting)| {
        let mut x = base.clone();
        x.key = key;
        f(&mut x);
        x
    };
    let q0 = |x: &mut Setting| x.pm_qos = PmQos::Us(0);
    let all = vec![
        base.clone(),
        s(DEFAULT_KEY, &q0),
        s("fifo", &|x| x.fifo = true),
        s("mlockall", &|x| x.mlockall = true),
        s("slack-50us", &|x| x.slack = Duration::from_micros(50)),
        s("fifo+mlockall", &|x| {
            x.fifo = true;
            x.mlockall = true
        }),
        s("pmqos-0+fifo", &|x| {
            q0(x);
            x.fifo = true
        }),
        s("pmqos-0+mlockall", &|x| {
            q0(x);
            x.mlockall = true
        }),
        s("pmqos-0+fifo+mlockall", &|x| {
            q0(x);
            x.fifo = true;
            x.mlockall = true
        }),
        s("window-150us", &|x| {
            x.window = Some(Duration::from_micros(150))
        }),
        s("window-300us", &|x| {
            x.window = Some(Duration::from_micros(300))
        }),
        s(FULL_SPIN_KEY, &|x| {
            x.wait = WaitStrategy::Spin;
            x.window = Some(Duration::ZERO)
        }),
    ];
    if quick {
        all.into_iter()
            .filter(|x| {
                [
                    "pmqos-off",
                    DEFAULT_KEY,
                    "pmqos-0+fifo+mlockall",
                    FULL_SPIN_KEY,
                ]
                .contains(&x.key)
            })
            .collect()
    } else {
        all
    }
}

impl Setting {
    /// The spin window this setting runs with.
    pub fn spin_window(&self, plan: &BenchPlan) -> Duration {
        match self.window {
            None => plan.spin_window,
            Some(w) if w.is_zero() => plan.period,
            Some(w) => w,
        }
    }

    /// The pair it runs as (always iceoryx2).
    pub fn pair(&self) -> Pair {
        Pair {
            wait: self.wait,
            ..Pair::DEFAULT
        }
    }

    /// Writes its config, `dir/bench-config-<key>.toml`.
    pub fn write_config(&self, plan: &BenchPlan, dir: &Path) -> Result<PathBuf, ToolError> {
        let pm = match self.pm_qos.requested_us() {
            None => toml::Value::from("off"),
            Some(v) => toml::Value::from(v),
        };
        let mut edits = vec![
            ("wait", self.wait.to_string().into()),
            (
                "spin_window",
                format_duration(self.spin_window(plan)).into(),
            ),
            ("pm_qos_us", pm),
            ("mlockall", self.mlockall.into()),
            ("timer_slack", format_duration(self.slack).into()),
        ];
        if self.fifo {
            edits.push(("fifo_priority", i64::from(RT_PRIORITY).into()));
        }
        super::loops::write_config_as(
            plan,
            dir,
            &format!("bench-config-{}.toml", self.key.replace('+', "_")),
            &edits,
            if self.fifo { &[] } else { &["fifo_priority"] },
        )
    }
}

/// One entry of `rt_matrix`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MatrixResult {
    /// The wait strategy.
    pub wait: String,
    /// The spin window, s.
    pub spin_window_s: f64,
    /// `loop.pm_qos_us` (`null`: off).
    pub pm_qos_us: Option<i64>,
    /// `loop.fifo_priority`.
    pub fifo_priority: Option<i32>,
    /// `loop.mlockall`.
    pub mlockall_asked: bool,
    /// `loop.timer_slack`, ns.
    pub timer_slack_ns: u64,
    /// The machine's PM QoS bound before each run (other processes' requests), µs.
    pub machine_pm_qos_us: Vec<Option<i32>>,
    /// What the daemons were granted, merged over the runs.
    pub rt: RtReport,
    /// The loop's figures, its runs merged.
    #[serde(flatten)]
    pub result: LoopResult,
}

/// The runs of one setting.
#[derive(Debug, Clone, Default)]
pub struct SettingRuns {
    /// The runs.
    pub runs: PairRuns,
    /// The machine's PM QoS bound before each.
    pub machine_pm_qos_us: Vec<Option<i32>>,
    /// The daemons' RT, merged.
    pub rt: Option<RtReport>,
}

impl SettingRuns {
    /// bench.json's entry.
    pub fn result(&self, s: &Setting, plan: &BenchPlan) -> MatrixResult {
        MatrixResult {
            wait: s.wait.to_string(),
            spin_window_s: s.spin_window(plan).as_secs_f64(),
            pm_qos_us: s.pm_qos.requested_us(),
            fifo_priority: s.fifo.then_some(RT_PRIORITY),
            mlockall_asked: s.mlockall,
            timer_slack_ns: fuzzloop_rt::clock::duration_ns(s.slack),
            machine_pm_qos_us: self.machine_pm_qos_us.clone(),
            rt: self.rt.clone().unwrap_or_default(),
            result: self.runs.result(),
        }
    }
}

/// The late commands of `l`, % of its ticks.
pub fn late_pct(l: &LoopResult) -> f64 {
    if l.ticks > 0 {
        100.0 * l.late_commands as f64 / l.ticks as f64
    } else {
        0.0
    }
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// `rt-matrix.png`: late commands (%) and control-delay p99 (µs, log) against the CPU of both
/// daemons (% of one core, summed), one labelled point per setting; the default in red.
pub fn plot(
    path: &Path,
    matrix: &BTreeMap<String, MatrixResult>,
    subtitle: &str,
) -> Result<PathBuf, PlotError> {
    let pts: Vec<(&str, f64, f64, f64)> = matrix
        .iter()
        .filter(|(_, m)| m.result.ticks > 0)
        .map(|(k, m)| {
            let r = &m.result;
            (
                k.as_str(),
                r.cpu_pct.plant + r.cpu_pct.controller,
                late_pct(r),
                (r.control_delay.p99 as f64 / 1e3).max(0.1),
            )
        })
        .collect();
    let xmax = pts.iter().map(|p| p.1).fold(10.0f64, f64::max) * 1.15;
    let lmax = pts.iter().map(|p| p.2).fold(0.01f64, f64::max) * 1.2;
    let (plo, phi) = pts.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
        (lo.min(p.3), hi.max(p.3))
    });
    let (plo, phi) = if plo.is_finite() {
        (
            10f64.powf(plo.log10().floor()),
            10f64
                .powf(phi.log10().ceil())
                .max(10f64.powf(plo.log10().floor()) * 10.0),
        )
    } else {
        (1.0, 1000.0)
    };
    {
        let root = BitMapBackend::new(path, (1500, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let root = root
            .titled(
                &format!("fuzzloop bench: RT matrix, iceoryx2, Example 1  —  {subtitle}"),
                ("sans-serif", 20).into_font().style(FontStyle::Bold),
            )
            .map_err(|e| err(path, e))?;
        let panels = root.split_evenly((1, 2));
        let label = |k: &str| {
            if k == DEFAULT_KEY {
                format!("{k} (default)")
            } else {
                k.to_string()
            }
        };
        let colour = |k: &str| {
            if k == DEFAULT_KEY {
                RGBColor(214, 39, 40)
            } else {
                RGBColor(31, 100, 200)
            }
        };
        {
            let mut c = ChartBuilder::on(&panels[0])
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..xmax, 0.0..lmax)
                .map_err(|e| err(path, e))?;
            c.configure_mesh()
                .x_desc("CPU, plant + controller (% of one core)")
                .y_desc("late commands (% of ticks)")
                .label_style(("sans-serif", 15))
                .draw()
                .map_err(|e| err(path, e))?;
            for (k, x, y, _) in &pts {
                let col = colour(k);
                c.draw_series(std::iter::once(
                    EmptyElement::at((*x, *y))
                        + Circle::new((0, 0), 5, col.filled())
                        + Text::new(label(k), (7, -7), ("sans-serif", 13)),
                ))
                .map_err(|e| err(path, e))?;
            }
        }
        {
            let mut c = ChartBuilder::on(&panels[1])
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..xmax, (plo..phi).log_scale())
                .map_err(|e| err(path, e))?;
            c.configure_mesh()
                .x_desc("CPU, plant + controller (% of one core)")
                .y_desc("control delay p99 (µs, log scale)")
                .label_style(("sans-serif", 15))
                .draw()
                .map_err(|e| err(path, e))?;
            for (k, x, _, y) in &pts {
                let col = colour(k);
                c.draw_series(std::iter::once(
                    EmptyElement::at((*x, *y))
                        + Circle::new((0, 0), 5, col.filled())
                        + Text::new(label(k), (7, -7), ("sans-serif", 13)),
                ))
                .map_err(|e| err(path, e))?;
            }
        }
        root.present().map_err(|e| err(path, e))?;
    }
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrix_has_the_default_and_full_spin_and_quick_a_subset() {
        let full = settings(false);
        let keys: Vec<&str> = full.iter().map(|s| s.key).collect();
        assert_eq!(full.len(), 12);
        assert!(keys.contains(&DEFAULT_KEY) && keys.contains(&FULL_SPIN_KEY));
        let mut dedup = keys.clone();
        dedup.sort_unstable();
        dedup.dedup();
        assert_eq!(dedup.len(), keys.len(), "distinct keys");
        let d = full.iter().find(|s| s.key == DEFAULT_KEY).unwrap();
        let lp = fuzzloop_rt::config::LoopConfig::default();
        assert_eq!(
            (d.pm_qos, d.fifo, d.mlockall, d.slack, d.wait),
            (lp.pm_qos_us, false, lp.mlockall, lp.timer_slack, lp.wait),
            "the default setting is the config's default"
        );
        let quick = settings(true);
        assert_eq!(quick.len(), 4);
        assert!(quick.iter().all(|q| full.contains(q)));
    }
}
