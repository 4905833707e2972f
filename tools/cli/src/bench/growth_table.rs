//! The Markdown of issue 16's two sweeps, part of `bench.md`: the payload sweep (one-way p50 /
//! p99 per transport and size, the ratios to iceoryx2 and to the machine's own copy, the
//! crossover) and the cost table of the law as the system grows (with its measured growth).

use std::fmt::Write as _;

use super::BenchReport;
use super::payload::{self, SIZES};
use super::size::SizeReport;
use super::us;
use crate::bench::curves::bytes_label;

fn ratio(r: Option<f64>) -> String {
    match r {
        Some(r) if r >= 10.0 => format!("{r:.0}×"),
        Some(r) => format!("{r:.2}×"),
        None => "–".into(),
    }
}

/// The payload sweep's section (nothing when it did not run).
pub fn payload_section(s: &mut String, r: &BenchReport) {
    let sw = &r.payload_sweep;
    if sw.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n### Payload sweep: one message of 64 B … 4 MiB, one-way (`payload-sweep.png`)\n\n\
         From the payload complete in the sender's memory to the receiver having read its last \
         byte: iceoryx2 reads it in place in the loaned sample, UDS (a stream socket pair) and UDP \
         into the receiver's buffer. Two pinned threads (cores {} and {}), both spinning, one \
         message in flight. `memcpy` is one core copying the same bytes, the least any copying \
         transport pays. p50 / p99 in µs.\n",
        r.settings.cores[0], r.settings.cores[1]
    );
    let _ = writeln!(
        s,
        "| size | memcpy | iceoryx2 | uds | udp | uds / iceoryx2 (p50) | udp / iceoryx2 (p50) | iceoryx2 / memcpy (p50) | n |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for size in SIZES {
        let k = payload::key(size);
        let cell = |t: &str| match sw.get(t).and_then(|m| m.get(&k)) {
            Some(p) => match (&p.one_way, &p.not_applicable) {
                (Some(o), _) => format!("{} / {}", us(o.p50), us(o.p99)),
                (None, Some(_)) => "n/a".into(),
                (None, None) => "–".into(),
            },
            None => "–".into(),
        };
        let mc = r.payload_memcpy.get(&k);
        let iox = sw
            .get("iceoryx2")
            .and_then(|m| m.get(&k))
            .and_then(|p| p.one_way.as_ref());
        let over_memcpy = match (iox, mc) {
            (Some(a), Some(b)) if b.p50 > 0 => Some(a.p50 as f64 / b.p50 as f64),
            _ => None,
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            bytes_label(size as f64),
            mc.map(|m| format!("{} / {}", us(m.p50), us(m.p99)))
                .unwrap_or_else(|| "–".into()),
            cell("iceoryx2"),
            cell("uds"),
            cell("udp"),
            ratio(payload::ratio_p50(sw, "iceoryx2", "uds", size)),
            ratio(payload::ratio_p50(sw, "iceoryx2", "udp", size)),
            over_memcpy
                .map(|v| format!("{v:.2}"))
                .unwrap_or_else(|| "–".into()),
            iox.map(|o| o.count.to_string()).unwrap_or_default(),
        );
    }
    let cross = |a: &str, b: &str| match payload::crossover(sw, a, b) {
        Some(c) => format!("from {} up", bytes_label(c as f64)),
        None => "at no size measured".into(),
    };
    let _ = writeln!(
        s,
        "\nCrossover (p50, from this size up iceoryx2 stays below): against UDS {}; against UDP {}. \
         UDP is not applicable above {} B (its datagram limit).",
        cross("iceoryx2", "uds"),
        cross("iceoryx2", "udp"),
        payload::UDP_MAX
    );
}

/// The cost table's section (nothing when it did not run).
pub fn size_section(s: &mut String, sr: Option<&SizeReport>) {
    let Some(sr) = sr else { return };
    let _ = writeln!(
        s,
        "\n### Cost of the law as the system grows (`system-size.png`)\n\n\
         n chains of m integrators, the paper's FLS layout (5 rules per step; the last step's \
         FLS reads every x̂, `all`, or its own subsystem's, `own`). Virtual loop at T = 1 ms on the \
         controller's core: compute per step (µs) on `CLOCK_MONOTONIC` (p50, p99, max: what a loop \
         sees) and on the thread's CPU clock (`cpu p50`, `cpu p99`: the law's own work, without \
         other processes' preemptions). `resets`: times the loop left its bound (±1e6) and was \
         restarted from the initial state (its figures are then those of the steps near it). \
         `T min`: the shortest period of the grid (20 µs … 50 ms) at which the virtual loop keeps \
         compute p99 ≤ 25 % of T. `late @1ms`, `@500us`: late commands / ticks of a real run with \
         the full-spin waits (bounded loops only).\n"
    );
    let _ = writeln!(
        s,
        "| size | last FLS | n_c | method | p50 | p99 | max | cpu p50 | cpu p99 | resets | T min | late @1ms | late @500us |\n|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for (k, p) in &sr.points {
        let size = k.split('/').next().unwrap_or(k);
        let real = |key: &str| match p.real.get(key) {
            Some(r) => format!(
                "{} / {}{}",
                r.late_commands,
                r.ticks,
                if r.aborted.is_some() {
                    " (stopped)"
                } else {
                    ""
                }
            ),
            None => "–".into(),
        };
        let (p50, p99, max) = match &p.compute {
            Some(c) => (us(c.p50), us(c.p99), us(c.max)),
            None => ("–".into(), "–".into(), "–".into()),
        };
        let (cpu50, cpu99) = match &p.compute_cpu {
            Some(c) => (us(c.p50), us(c.p99)),
            None => ("–".into(), "–".into()),
        };
        let method = match (&p.refused, p.bounded) {
            (Some(_), _) => format!("{} (refused)", p.method),
            (None, false) => format!("{} (unbounded)", p.method),
            _ => p.method.clone(),
        };
        let _ = writeln!(
            s,
            "| {size} | {} | {} | {method} | {p50} | {p99} | {max} | {cpu50} | {cpu99} | {} | {} | {} | {} |",
            p.last_fls_inputs,
            p.states,
            p.resets,
            p.min_period_s
                .map(|t| fuzzloop_rt::duration::format_duration(
                    std::time::Duration::from_secs_f64(t)
                ))
                .unwrap_or_else(|| "–".into()),
            real("1ms"),
            real("500us"),
        );
    }
    if !sr.growth.is_empty() {
        let _ = writeln!(s, "\nMeasured growth of the median on the CPU clock:\n");
        for g in &sr.growth {
            let v = if g.value.abs() >= 0.01 || g.value == 0.0 {
                format!("{:.2}", g.value)
            } else {
                format!("{:.3e}", g.value)
            };
            let _ = writeln!(s, "- {}: {v}", g.what);
        }
    }
}
