//! The bench's tables (Markdown, printed and written to `bench.md`) and issue 4's targets as
//! measured ratios.
//!
//! Every latency is in µs. A ratio column divides the pair's figure by the reference pair's:
//! `×iox same wait` by `iceoryx2` with the same wait strategy, `×default` by `iceoryx2-predict`,
//! each as `p50 / p99` (a ratio of 5 means five times the latency of the reference).

use std::fmt::Write as _;

use fuzzloop_rt::latency::Percentiles;
use fuzzloop_transport::select::TransportKind;

use super::{BenchReport, Pair, Target};
use fuzzloop_rt::config::WaitStrategy;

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

fn ratio(a: u64, b: u64) -> Option<f64> {
    (a > 0 && b > 0).then(|| a as f64 / b as f64)
}

fn fmt_ratio(r: Option<f64>) -> String {
    match r {
        Some(r) if r >= 10.0 => format!("{r:.0}"),
        Some(r) => format!("{r:.2}"),
        None => "–".into(),
    }
}

fn ratios(p: &Percentiles, reference: Option<&Percentiles>) -> String {
    match reference {
        Some(r) if r.count > 0 && p.count > 0 => format!(
            "{} / {}",
            fmt_ratio(ratio(p.p50, r.p50)),
            fmt_ratio(ratio(p.p99, r.p99))
        ),
        _ => "–".into(),
    }
}

fn cells(p: &Percentiles) -> String {
    if p.count == 0 {
        return "– | – | – | – | – | – | 0".into();
    }
    format!(
        "{} | {} | {} | {} | {} | {} | {}",
        us(p.p50),
        us(p.p90),
        us(p.p99),
        us(p.p999),
        us(p.p9999),
        us(p.max),
        p.count
    )
}

fn parse_pair(key: &str) -> Option<Pair> {
    let (t, w) = key.rsplit_once('-')?;
    let transport = t.parse::<TransportKind>().ok()?;
    let wait = match w {
        "spin" => WaitStrategy::Spin,
        "predict" => WaitStrategy::Predict,
        "blocking" => WaitStrategy::Blocking,
        _ => return None,
    };
    Some(Pair { transport, wait })
}

/// Picks one phase out of a loop result.
type Phase = fn(&super::LoopResult) -> &Percentiles;

const HEADER: &str = "| pair | phase | p50 | p90 | p99 | p99.9 | p99.99 | max | n | ×iox same wait (p50 / p99) | ×default (p50 / p99) |";
const RULE: &str = "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|";

/// All the tables, as Markdown.
pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let st = &r.settings;
    let _ = writeln!(
        s,
        "## fuzzloop bench, {} UTC\n\n`{}`\n\nMachine: {} CPUs, {}, kernel {}; RT throttle {}. \
         Cores {} (plant, ping, timer) and {} (controller, pong). T = {} µs, spin window {} µs, \
         loop runs {} × {} s per pair (interleaved), ping-pong {} round trips per pair at T, \
         timer baseline 4 × {} s. RT: FIFO {}, mlockall {}{}. Took {:.0} s; load average {:.2} at \
         the start, {:.2} at the end (other work on the machine disturbs the tails).\n",
        st.started_utc,
        st.command,
        m.cpus,
        m.cpu_model,
        m.kernel,
        m.rt_throttle_us
            .map(|[a, b]| format!("{a}/{b} µs"))
            .unwrap_or_else(|| "unknown".into()),
        st.cores[0],
        st.cores[1],
        st.period_s * 1e6,
        st.spin_window_s * 1e6,
        st.rounds,
        st.duration_s_per_loop,
        st.pingpong_n,
        st.baseline_duration_s,
        st.rt
            .fifo_priority
            .map(|p| p.to_string())
            .unwrap_or_else(|| "no".into()),
        if st.rt.mlockall { "yes" } else { "no" },
        if st.rt.refused.is_empty() {
            String::new()
        } else {
            format!(" (refused: {})", st.rt.refused.join("; "))
        },
        st.wall_s,
        st.loadavg[0][0],
        st.loadavg[1][0]
    );
    let _ = writeln!(
        s,
        "Latencies in µs. Ratios: the pair's figure over `iceoryx2` with the same wait, and over \
         the default `iceoryx2-predict` (p50 / p99; 5 = five times slower).\n"
    );

    let pairs: Vec<Pair> = st.pairs.iter().filter_map(|k| parse_pair(k)).collect();

    let _ = writeln!(
        s,
        "### (a) Transport floor: ping-pong of one sample, two pinned processes\n"
    );
    let _ = writeln!(s, "{HEADER}\n{RULE}");
    for pair in &pairs {
        let Some(pp) = r.pingpong.get(&pair.key()) else {
            continue;
        };
        let same = r.pingpong.get(&pair.iceoryx2_same_wait().key());
        let def = r.pingpong.get(&Pair::DEFAULT.key());
        for (phase, p, sp, dp) in [
            (
                "one_way = rtt/2",
                &pp.one_way,
                same.map(|x| &x.one_way),
                def.map(|x| &x.one_way),
            ),
            (
                "y_oneway",
                &pp.y_oneway,
                same.map(|x| &x.y_oneway),
                def.map(|x| &x.y_oneway),
            ),
            ("rtt", &pp.rtt, same.map(|x| &x.rtt), def.map(|x| &x.rtt)),
        ] {
            let _ = writeln!(
                s,
                "| {} | {phase} | {} | {} | {} |",
                pair.key(),
                cells(p),
                ratios(p, sp),
                ratios(p, dp)
            );
        }
    }

    if !r.pingpong_hot.is_empty() {
        let _ = writeln!(
            s,
            "\n### (a′) Hot floor: the same ping-pong back to back (20 µs pace), spinning, caches hot\n"
        );
        let _ = writeln!(s, "{HEADER}\n{RULE}");
        let iox = r.pingpong_hot.get("iceoryx2-spin");
        for (key, pp) in &r.pingpong_hot {
            for (phase, p, rp) in [
                ("one_way = rtt/2", &pp.one_way, iox.map(|x| &x.one_way)),
                ("y_oneway", &pp.y_oneway, iox.map(|x| &x.y_oneway)),
                ("rtt", &pp.rtt, iox.map(|x| &x.rtt)),
            ] {
                let _ = writeln!(
                    s,
                    "| {key} | {phase} | {} | {} | – |",
                    cells(p),
                    ratios(p, rp)
                );
            }
        }
    }

    if !r.loops.is_empty() {
        let _ = writeln!(
            s,
            "\n### (b) Closed loop: Example 1, both daemons, interleaved rounds\n"
        );
        let _ = writeln!(
            s,
            "| pair | late commands | ticks | overruns | CPU plant % | CPU controller % | CPU total % | ×default CPU |\n|---|---:|---:|---:|---:|---:|---:|---:|"
        );
        let def_cpu = r
            .loops
            .get(&Pair::DEFAULT.key())
            .map(|l| l.cpu_pct.plant + l.cpu_pct.controller);
        for pair in &pairs {
            let Some(l) = r.loops.get(&pair.key()) else {
                continue;
            };
            let total = l.cpu_pct.plant + l.cpu_pct.controller;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {} |",
                pair.key(),
                l.late_commands,
                l.ticks,
                l.overruns,
                l.cpu_pct.plant,
                l.cpu_pct.controller,
                total,
                def_cpu
                    .filter(|d| *d > 0.0)
                    .map(|d| format!("{:.2}", total / d))
                    .unwrap_or_else(|| "–".into())
            );
        }
        let _ = writeln!(s, "\n{HEADER}\n{RULE}");
        for pair in &pairs {
            let Some(l) = r.loops.get(&pair.key()) else {
                continue;
            };
            let same = r.loops.get(&pair.iceoryx2_same_wait().key());
            let def = r.loops.get(&Pair::DEFAULT.key());
            let phases: [(&str, Phase); 5] = [
                ("wake", |l| &l.wake),
                ("y_oneway", |l| &l.y_oneway),
                ("compute", |l| &l.compute),
                ("v_oneway", |l| &l.v_oneway),
                ("control_delay", |l| &l.control_delay),
            ];
            for (phase, f) in phases {
                let _ = writeln!(
                    s,
                    "| {} | {phase} | {} | {} | {} |",
                    pair.key(),
                    cells(f(l)),
                    ratios(f(l), same.map(f)),
                    ratios(f(l), def.map(f))
                );
            }
        }
    }

    let _ = writeln!(
        s,
        "\n### (c) Timer baseline: the plant's ticker on core {}, no IPC\n",
        st.cores[0]
    );
    let _ = writeln!(
        s,
        "| wait | p50 | p90 | p99 | p99.9 | p99.99 | max | n |\n|---|---:|---:|---:|---:|---:|---:|---:|"
    );
    let _ = writeln!(
        s,
        "| hybrid sleep + spin ({} µs window), as the loop | {} |",
        st.spin_window_s * 1e6,
        cells(&r.timer_baseline.wake)
    );
    let _ = writeln!(
        s,
        "| sleep only (cyclictest): the VM's wake-up | {} |",
        cells(&r.timer_baseline.wake_sleep_only)
    );
    let _ = writeln!(
        s,
        "| hybrid, default 50 µs timer slack | {} |",
        cells(&r.timer_baseline.wake_default_slack)
    );
    let _ = writeln!(
        s,
        "| sleep only, default 50 µs timer slack | {} |",
        cells(&r.timer_baseline.wake_sleep_only_default_slack)
    );

    if let Some(sweep) = &r.sweep {
        let _ = writeln!(s, "\n### Rate sweep: iceoryx2-predict\n");
        let _ = writeln!(
            s,
            "| period | ticks | late commands | late % | overruns | control delay p50 | p99 | p99.9 | max |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        for p in sweep {
            let _ = writeln!(
                s,
                "| {} µs | {} | {} | {:.3} | {} | {} | {} | {} | {} |{}",
                p.period_s * 1e6,
                p.ticks,
                p.late_commands,
                p.late_pct,
                p.overruns,
                us(p.control_delay.p50),
                us(p.control_delay.p99),
                us(p.control_delay.p999),
                us(p.control_delay.max),
                p.aborted
                    .as_ref()
                    .map(|a| format!(" aborted: {a}"))
                    .unwrap_or_default()
            );
        }
    }

    let _ = writeln!(s, "\n### Issue 4's targets, as measured in this run\n");
    let _ = writeln!(
        s,
        "| target | measured | wanted | met |\n|---|---:|---|---|"
    );
    for t in &r.targets {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            t.name,
            t.value
                .map(|v| if v >= 100.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v:.2}")
                })
                .unwrap_or_else(|| "not measured".into()),
            t.target,
            match t.met {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "–",
            }
        );
    }
    s
}

fn target(name: String, value: Option<f64>, wanted: &str, ok: impl Fn(f64) -> bool) -> Target {
    Target {
        name,
        value,
        target: wanted.to_string(),
        met: value.map(ok),
    }
}

/// Issue 4's targets (and issue 3's loop figures) from a report.
pub fn targets(r: &BenchReport) -> Vec<Target> {
    let mut t = Vec::new();
    let pp = |k: &str| r.pingpong.get(k);
    let lp = |k: &str| r.loops.get(k);
    let div = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (Some(a), Some(b)) => ratio(a, b),
        _ => None,
    };
    let hot = |k: &str| r.pingpong_hot.get(k);
    for (other, want, wanted) in [("udp", 5.0, ">= 5"), ("uds", 3.0, ">= 3")] {
        let o = format!("{other}-spin");
        t.push(target(
            format!("hot ping-pong one_way p50, {o} / iceoryx2-spin"),
            div(
                hot(&o).map(|x| x.one_way.p50),
                hot("iceoryx2-spin").map(|x| x.one_way.p50),
            ),
            wanted,
            |v| v >= want,
        ));
    }
    for wait in ["spin", "predict"] {
        let iox = format!("iceoryx2-{wait}");
        for (other, want, wanted) in [("udp", 5.0, ">= 5"), ("uds", 3.0, ">= 3")] {
            let o = format!("{other}-{wait}");
            t.push(target(
                format!("ping-pong one_way p50, {o} / {iox}"),
                div(
                    pp(&o).map(|x| x.one_way.p50),
                    pp(&iox).map(|x| x.one_way.p50),
                ),
                wanted,
                |v| v >= want,
            ));
            t.push(target(
                format!("loop y_oneway p50, {o} / {iox}"),
                div(
                    lp(&o).map(|x| x.y_oneway.p50),
                    lp(&iox).map(|x| x.y_oneway.p50),
                ),
                wanted,
                |v| v >= want,
            ));
            t.push(target(
                format!("loop v_oneway p50, {o} / {iox}"),
                div(
                    lp(&o).map(|x| x.v_oneway.p50),
                    lp(&iox).map(|x| x.v_oneway.p50),
                ),
                wanted,
                |v| v >= want,
            ));
        }
    }
    let def = Pair::DEFAULT.key();
    t.push(target(
        format!("loop control_delay p50, udp-blocking / {def}"),
        div(
            lp("udp-blocking").map(|x| x.control_delay.p50),
            lp(&def).map(|x| x.control_delay.p50),
        ),
        ">= 10",
        |v| v >= 10.0,
    ));
    let cpu = |k: &str| lp(k).map(|x| x.cpu_pct.plant + x.cpu_pct.controller);
    t.push(target(
        format!("loop CPU (plant + controller), {def} / udp-blocking"),
        match (cpu(&def), cpu("udp-blocking")) {
            (Some(a), Some(b)) if b > 0.0 => Some(a / b),
            _ => None,
        },
        "<= 2",
        |v| v <= 2.0,
    ));
    for wait in ["predict", "spin"] {
        let k = format!("iceoryx2-{wait}");
        t.push(target(
            format!("near the floor: loop y_oneway p50 / ping-pong one_way p50, {k}"),
            div(
                lp(&k).map(|x| x.y_oneway.p50),
                pp(&k).map(|x| x.one_way.p50),
            ),
            "<= 3",
            |v| v <= 3.0,
        ));
    }
    let at_1khz = (r.settings.period_s - 1e-3).abs() < 1e-9;
    let cd = lp(&def).map(|x| x.control_delay);
    t.push(target(
        format!(
            "{def} control_delay p99, µs{}",
            if at_1khz {
                " (1 kHz)"
            } else {
                " (not at 1 kHz: T differs)"
            }
        ),
        cd.filter(|p| p.count > 0).map(|p| p.p99 as f64 / 1e3),
        "<= 20",
        |v| v <= 20.0,
    ));
    t.push(target(
        format!("{def} control_delay p50, µs (issue 3)"),
        cd.filter(|p| p.count > 0).map(|p| p.p50 as f64 / 1e3),
        "<= 5",
        |v| v <= 5.0,
    ));
    let late = lp(&def).filter(|x| x.ticks > 0);
    t.push(target(
        format!("{def} late commands, % (issue 3, there over 60 s)"),
        late.map(|x| 100.0 * x.late_commands as f64 / x.ticks as f64),
        "< 0.01",
        |v| v < 0.01,
    ));
    t.push(target(
        format!("{def} controller CPU, % (issue 3)"),
        lp(&def).map(|x| x.cpu_pct.controller),
        "<= 10",
        |v| v <= 10.0,
    ));
    let shortest = r.sweep.as_ref().and_then(|s| {
        s.iter()
            .filter(|p| p.ticks > 0 && p.late_pct < 0.1 && p.aborted.is_none())
            .map(|p| p.period_s)
            .reduce(f64::min)
    });
    t.push(Target {
        name: "stretch: shortest swept period with < 0.1 % late commands, µs".into(),
        value: shortest.map(|s| s * 1e6),
        target: "<= 100".into(),
        met: match (&r.sweep, shortest) {
            (None, _) => None,
            (Some(_), None) => Some(false),
            (Some(_), Some(s)) => Some(s <= 100e-6 + 1e-12),
        },
    });
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latencies_and_ratios_format() {
        assert_eq!(us(1_234), "1.23");
        assert_eq!(us(12_345), "12.3");
        assert_eq!(us(123_456), "123");
        let a = Percentiles {
            p50: 10_000,
            p99: 40_000,
            count: 5,
            ..Default::default()
        };
        let b = Percentiles {
            p50: 2_000,
            p99: 20_000,
            count: 5,
            ..Default::default()
        };
        assert_eq!(ratios(&a, Some(&b)), "5.00 / 2.00");
        assert_eq!(ratios(&a, None), "–");
        assert_eq!(ratios(&a, Some(&Percentiles::default())), "–");
        assert_eq!(fmt_ratio(Some(42.4)), "42");
        assert_eq!(
            parse_pair("udp-blocking").map(|p| p.key()).as_deref(),
            Some("udp-blocking")
        );
        assert_eq!(parse_pair("tcp-spin"), None);
    }
}
