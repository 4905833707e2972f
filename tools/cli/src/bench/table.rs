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

pub use super::us;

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
    header_section(&mut s, r);
    let pairs: Vec<Pair> = r
        .settings
        .pairs
        .iter()
        .filter_map(|k| parse_pair(k))
        .collect();
    pingpong_section(&mut s, r, &pairs);
    hot_floor_section(&mut s, r);
    closed_loop_section(&mut s, r, &pairs);
    timer_section(&mut s, r);
    sweep_section(&mut s, r);
    floor_sections(&mut s, r, &pairs);
    matrix_section(&mut s, r);
    super::growth_table::payload_section(&mut s, r);
    super::growth_table::size_section(&mut s, r.system_size.as_ref());
    targets_section(&mut s, r);
    s
}

/// The title: the machine, the settings, the load; and how to read the ratios.
fn header_section(s: &mut String, r: &BenchReport) {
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
}

/// (a) The transport floor: ping-pong at T, per pair.
fn pingpong_section(s: &mut String, r: &BenchReport, pairs: &[Pair]) {
    let _ = writeln!(
        s,
        "### (a) Transport floor: ping-pong of one sample, two pinned processes\n"
    );
    let _ = writeln!(s, "{HEADER}\n{RULE}");
    for pair in pairs {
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
}

/// (a′) The hot floor, when it ran.
fn hot_floor_section(s: &mut String, r: &BenchReport) {
    if r.pingpong_hot.is_empty() {
        return;
    }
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

/// (b) The closed loop, when it ran: late commands and CPU per pair, then the phases.
fn closed_loop_section(s: &mut String, r: &BenchReport, pairs: &[Pair]) {
    if r.loops.is_empty() {
        return;
    }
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
    for pair in pairs {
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
    for pair in pairs {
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

/// (c) The timer baseline.
fn timer_section(s: &mut String, r: &BenchReport) {
    let st = &r.settings;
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
}

/// The rate sweep, when asked for.
fn sweep_section(s: &mut String, r: &BenchReport) {
    let Some(sweep) = &r.sweep else {
        return;
    };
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

/// Issue 3's, 4's and 15's targets, as measured.
fn targets_section(s: &mut String, r: &BenchReport) {
    let _ = writeln!(
        s,
        "\n### Targets (issues 3, 4 and 15), as measured in this run\n"
    );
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
}
/// Late commands per second of loop time.
fn late_per_s(late: u64, ticks: u64, period_s: f64) -> f64 {
    let secs = ticks as f64 * period_s;
    if secs > 0.0 { late as f64 / secs } else { 0.0 }
}

/// The stall floor, and every loop beside it.
fn floor_sections(s: &mut String, r: &BenchReport, pairs: &[Pair]) {
    if r.stall_floor.is_empty() {
        return;
    }
    let st = &r.settings;
    let deadline_s = st.period_s * st.command_deadline;
    let dkey =
        fuzzloop_rt::duration::format_duration(std::time::Duration::from_secs_f64(deadline_s));
    let _ = writeln!(
        s,
        "\n### Stall floor: a thread spinning on `CLOCK_MONOTONIC`, pinned, alone on each loop core and on both at once ({} s each)\n",
        st.floor_s
    );
    let _ = writeln!(
        s,
        "Gaps between consecutive clock reads, µs, and how many per second reach each threshold \
         (`both`: the gaps of either core, per second). The command deadline is \
         {dkey} (command_deadline·T).\n"
    );
    let _ = writeln!(
        s,
        "| where | p50 | p90 | p99 | p99.9 | p99.99 | max | n | ≥ 20 µs /s | ≥ 100 µs /s | ≥ 500 µs /s | ≥ deadline {dkey} /s |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for (k, e) in &r.stall_floor {
        let g = |t: &str| {
            e.per_s_over
                .get(t)
                .map(|v| format!("{v:.2}"))
                .unwrap_or_else(|| "–".into())
        };
        let _ = writeln!(
            s,
            "| {k} | {} | {} | {} | {} | {} |",
            cells(&e.gaps),
            g("20us"),
            g("100us"),
            g("500us"),
            g(&dkey)
        );
    }
    let both = r.stall_floor.get("both");
    let floor_rate = both.and_then(|b| b.per_s_over.get(&dkey)).copied();
    let rows: Vec<(String, &super::LoopResult)> = pairs
        .iter()
        .filter_map(|p| r.loops.get(&p.key()).map(|l| (p.key(), l)))
        .chain(
            r.rt_matrix
                .iter()
                .map(|(k, m)| (format!("rt_matrix {k}"), &m.result)),
        )
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n### Every loop beside the floor\n\nLate commands per second against the floor's gaps \
         ≥ the deadline per second (both cores spinning); the spin waits' control delay against \
         the spin floor (`both`'s gaps); predict and blocking against the timer-wake baseline \
         (hybrid wake, and sleep only).\n"
    );
    let _ = writeln!(
        s,
        "| loop | late /s | floor gaps ≥ {dkey} /s | late / floor | control delay p50 | p99 | max | reference | ref p50 | ref p99 | ref max |\n|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|"
    );
    let tb = &r.timer_baseline;
    for (name, l) in rows {
        let lps = late_per_s(l.late_commands, l.ticks, st.period_s);
        let spin = name.ends_with("-spin") || name.ends_with("full-spin");
        let sleeps = name.contains("blocking");
        let (rname, rp) = if spin {
            ("spin floor (both)", both.map(|b| b.gaps))
        } else if sleeps {
            ("timer wake, sleep only", Some(tb.wake_sleep_only))
        } else {
            ("timer wake, hybrid", Some(tb.wake))
        };
        let rp = rp.unwrap_or_default();
        let _ = writeln!(
            s,
            "| {name} | {lps:.2} | {} | {} | {} | {} | {} | {rname} | {} | {} | {} |",
            floor_rate
                .map(|f| format!("{f:.2}"))
                .unwrap_or_else(|| "–".into()),
            floor_rate
                .filter(|f| *f > 0.0)
                .map(|f| format!("{:.2}", lps / f))
                .unwrap_or_else(|| "–".into()),
            us(l.control_delay.p50),
            us(l.control_delay.p99),
            us(l.control_delay.max),
            us(rp.p50),
            us(rp.p99),
            us(rp.max),
        );
    }
}

/// The RT matrix's table.
fn matrix_section(s: &mut String, r: &BenchReport) {
    if r.rt_matrix.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n### RT matrix: iceoryx2, Example 1, under each setting (`rt-matrix.png`)\n\nThe default \
         is `{}` (predict, 50 µs spin window, `loop.pm_qos_us = 0`). `machine PM QoS` is the \
         machine's bound read before each run (2000000000 = no request): another process's \
         request turns `off` into on.\n",
        super::matrix::DEFAULT_KEY
    );
    let _ = writeln!(
        s,
        "| setting | wait | window µs | PM QoS | FIFO | mlockall | slack | late | late % | control delay p50 | p90 | p99 | max | CPU plant % | CPU controller % | granted | machine PM QoS |\n|---|---|---:|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"
    );
    for (k, m) in &r.rt_matrix {
        let l = &m.result;
        let granted = format!(
            "PM QoS {}, FIFO {}, mlockall {}{}",
            if m.rt.pm_qos_held { "held" } else { "no" },
            m.rt.fifo_priority
                .map(|p| p.to_string())
                .unwrap_or_else(|| "no".into()),
            if m.rt.mlockall { "yes" } else { "no" },
            if m.rt.refused.is_empty() {
                String::new()
            } else {
                format!("; refused: {}", m.rt.refused.join("; "))
            }
        );
        let _ = writeln!(
            s,
            "| {k} | {} | {:.0} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {:.1} | {:.1} | {granted} | {} |",
            m.wait,
            m.spin_window_s * 1e6,
            m.pm_qos_us
                .map(|v| format!("{v} µs"))
                .unwrap_or_else(|| "off".into()),
            m.fifo_priority
                .map(|p| p.to_string())
                .unwrap_or_else(|| "–".into()),
            if m.mlockall_asked { "yes" } else { "–" },
            crate::runner::supervise::short_ns(m.timer_slack_ns),
            l.late_commands,
            super::matrix::late_pct(l),
            us(l.control_delay.p50),
            us(l.control_delay.p90),
            us(l.control_delay.p99),
            us(l.control_delay.max),
            l.cpu_pct.plant,
            l.cpu_pct.controller,
            m.machine_pm_qos_us
                .iter()
                .map(|v| v.map(|v| v.to_string()).unwrap_or_else(|| "?".into()))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}

fn target(name: String, value: Option<f64>, wanted: &str, ok: impl Fn(f64) -> bool) -> Target {
    Target {
        name,
        value,
        target: wanted.to_string(),
        met: value.map(ok),
    }
}

/// The targets from a report: issue 15's (the default against full spin, in the RT matrix, and
/// against `udp-blocking`), issue 3's loop figures, and the rate sweep's stretch. Issue 4's
/// transport ratios (≥ 5×, ≥ 3×) and the p99 ≤ 20 µs target are retired (below this machine's
/// floor; see README); the ratios stay in the tables.
pub fn targets(r: &BenchReport) -> Vec<Target> {
    use super::matrix::{DEFAULT_KEY, FULL_SPIN_KEY};
    let mut t = Vec::new();
    let lp = |k: &str| r.loops.get(k);
    let div = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (Some(a), Some(b)) => ratio(a, b),
        _ => None,
    };
    let d = r.rt_matrix.get(DEFAULT_KEY).map(|m| &m.result);
    let fs = r.rt_matrix.get(FULL_SPIN_KEY).map(|m| &m.result);
    let late = |l: Option<&super::LoopResult>| {
        l.filter(|x| x.ticks > 0)
            .map(|x| 100.0 * x.late_commands as f64 / x.ticks as f64)
    };
    t.push(target(
        format!("rt_matrix {DEFAULT_KEY} late commands % minus {FULL_SPIN_KEY}'s (issue 15)"),
        match (late(d), late(fs)) {
            (Some(a), Some(b)) => Some(a - b),
            _ => None,
        },
        "<= 0",
        |v| v <= 0.0,
    ));
    for (q, f) in [("p50", 0usize), ("p99", 1)] {
        let pick = |l: &super::LoopResult| {
            if f == 0 {
                l.control_delay.p50
            } else {
                l.control_delay.p99
            }
        };
        t.push(target(
            format!("rt_matrix control_delay {q}, {DEFAULT_KEY} / {FULL_SPIN_KEY} (issue 15)"),
            div(d.map(pick), fs.map(pick)),
            "<= 1.5",
            |v| v <= 1.5,
        ));
    }
    for who in ["plant", "controller"] {
        t.push(target(
            format!("rt_matrix {DEFAULT_KEY} {who} CPU, % (issue 15)"),
            d.map(|x| {
                if who == "plant" {
                    x.cpu_pct.plant
                } else {
                    x.cpu_pct.controller
                }
            }),
            "<= 10",
            |v| v <= 10.0,
        ));
    }
    let def = Pair::DEFAULT.key();
    t.push(target(
        format!("loop control_delay p50, udp-blocking / {def} (issue 15)"),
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
    let cd = lp(&def).map(|x| x.control_delay);
    t.push(target(
        format!("{def} control_delay p50, µs (issue 3)"),
        cd.filter(|p| p.count > 0).map(|p| p.p50 as f64 / 1e3),
        "<= 5",
        |v| v <= 5.0,
    ));
    t.push(target(
        format!("{def} late commands, % (issue 3, there over 60 s)"),
        late(lp(&def)),
        "< 0.01",
        |v| v < 0.01,
    ));
    t.push(target(
        format!("{def} controller CPU, % (issue 3)"),
        lp(&def).map(|x| x.cpu_pct.controller),
        "<= 10",
        |v| v <= 10.0,
    ));
    t.push(target(
        "payload sweep one_way p50 at 1 MiB, uds / iceoryx2 (issue 16)".into(),
        super::payload::ratio_p50(&r.payload_sweep, "iceoryx2", "uds", 1 << 20),
        ">= 10",
        |v| v >= 10.0,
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
