//! The short human summary `fuzzloop sim` prints, and the spec §7 figures it compares against.

use crate::runner::report::Report;
use std::io::{self, Write};
use std::time::Duration;

/// The continuous-time figures of spec §7 (and the more precise RMS of spec §8's "continuous" row)
/// for one of the paper's examples, over t in [10, 20] s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpecFigures {
    /// max |y_i - y_{i,r}| per output (spec §7 table).
    pub max_abs_err: [f64; 2],
    /// RMS (y_i - y_{i,r}) per output (spec §8, continuous row; §7 rounds these to 2 digits).
    pub rms_err: [f64; 2],
    /// max |x - x̂| per state x11, x12, x21, x22 (spec §7).
    pub observer_max: [f64; 4],
    /// max |v_i| over [5, 20] s (spec §7).
    pub command_max: [f64; 2],
}

/// Spec §7's figures for `example1` and `example2`; `None` for any other config.
pub fn spec_figures(example: &str) -> Option<SpecFigures> {
    match example {
        "example1" => Some(SpecFigures {
            max_abs_err: [0.064, 0.037],
            rms_err: [0.0208, 0.0128],
            observer_max: [0.23, 1.22, 0.15, 1.34],
            command_max: [5.0, 3.6],
        }),
        "example2" => Some(SpecFigures {
            max_abs_err: [0.074, 0.032],
            rms_err: [0.0205, 0.0061],
            observer_max: [0.19, 1.01, 0.20, 1.04],
            command_max: [12.3, 7.1],
        }),
        _ => None,
    }
}

fn num(v: Option<f64>) -> String {
    match v {
        Some(x) => format!("{x:.4}"),
        None => "-".into(),
    }
}

/// Writes the summary of a run: what ran, whether it stayed bounded, the tail errors against spec §7
/// where the config is one of the paper's examples, and the time taken.
pub fn write_summary<W: Write>(w: &mut W, r: &Report) -> io::Result<()> {
    let source = match &r.example {
        Some(e) => format!("{e} (built-in)"),
        None => format!("{} ({})", r.name, r.config),
    };
    let fmt = |s: f64| fuzzloop_rt::duration::format_duration(Duration::from_secs_f64(s));
    writeln!(
        w,
        "fuzzloop {}: {source}, method {}, T = {}, {} = {} ticks",
        r.mode,
        r.method,
        fmt(r.period_s),
        fmt(r.duration_s),
        r.ticks
    )?;
    match &r.aborted {
        None => write!(
            w,
            "bounded: yes (every state finite and within ±{:e})",
            r.bound
        )?,
        Some(a) => write!(w, "ABORTED at t = {} s: {}", a.t_s, a.reason)?,
    }
    match r.wall_time_s {
        Some(s) => writeln!(w, "; the loop took {s:.2} s")?,
        None => writeln!(w)?,
    }
    // The spec's figures are for the window [10, 20] s of a 20 s run; compare only then.
    let spec = r
        .example
        .as_deref()
        .and_then(spec_figures)
        .filter(|_| r.window_s == [10.0, 20.0]);
    let [w0, w1] = r.window_s;
    writeln!(w, "tracking error over [{w0}, {w1}] s:")?;
    if spec.is_some() {
        writeln!(w, "  output    max|e|  (spec §7)     rms  (spec §7/§8)")?;
    } else {
        writeln!(w, "  output    max|e|        rms")?;
    }
    for (i, o) in r.outputs.iter().enumerate() {
        match spec.filter(|_| i < 2) {
            Some(s) => writeln!(
                w,
                "  {:<6} {:>9} {:>9.4}  {:>9} {:>9.4}",
                o.name,
                num(o.max_abs_err),
                s.max_abs_err[i],
                num(o.rms_err),
                s.rms_err[i]
            )?,
            None => writeln!(
                w,
                "  {:<6} {:>9}  {:>9}",
                o.name,
                num(o.max_abs_err),
                num(o.rms_err)
            )?,
        }
    }
    if let Some(obs) = &r.observer {
        write!(w, "observer max|x - xh|:")?;
        for (k, o) in obs.iter().enumerate() {
            write!(w, " {} {}", o.name, num(o.max_abs_err))?;
            if let Some(s) = spec.filter(|_| k < 4) {
                write!(w, " ({})", s.observer_max[k])?;
            }
        }
        writeln!(w)?;
    }
    write!(w, "command max|v|:")?;
    for c in &r.commands {
        write!(w, " {} {}", c.name, num(c.max_abs))?;
    }
    writeln!(w)
}

/// Writes the summary of a `run` (or `lockstep`): [`write_summary`]'s part, then the latency
/// table (p50/p90/p99/p99.9/p99.99/max per phase, in µs), the late commands and overruns, the RT
/// settings granted and refused, each daemon's CPU and exit, and the faults.
pub fn write_run_summary<W: Write>(w: &mut W, r: &Report) -> io::Result<()> {
    write_summary(w, r)?;
    if let Some(l) = &r.latency_ns {
        writeln!(
            w,
            "latency (µs)     {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"
        )?;
        for (name, p) in l.phases() {
            let Some(p) = p else {
                writeln!(w, "  {name:<14} (not measured: two clocks)")?;
                continue;
            };
            if p.count == 0 {
                writeln!(w, "  {name:<14} (not recorded)")?;
                continue;
            }
            let us = |ns: u64| ns as f64 / 1e3;
            writeln!(
                w,
                "  {name:<14} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8}",
                us(p.p50),
                us(p.p90),
                us(p.p99),
                us(p.p999),
                us(p.p9999),
                us(p.max),
                p.count
            )?;
        }
    }
    if let (Some(late), Some(overruns)) = (r.late_commands, r.overruns) {
        let pct = if r.ticks_run > 0 {
            100.0 * late as f64 / r.ticks_run as f64
        } else {
            0.0
        };
        writeln!(
            w,
            "late commands: {late} of {} ticks ({pct:.3} %); overruns: {overruns}",
            r.ticks_run
        )?;
    }
    if let Some(rt) = &r.rt {
        writeln!(
            w,
            "RT: cores {:?}, SCHED_FIFO {}, mlockall {}, PM QoS {}",
            rt.cores,
            rt.fifo_priority
                .map_or("not in force".to_string(), |p| format!("priority {p}")),
            if rt.mlockall { "on" } else { "off" },
            match (rt.pm_qos_us, rt.pm_qos_held) {
                (None, _) => "off".to_string(),
                (Some(v), true) => format!("{v} µs held (the idle cores poll)"),
                (Some(v), false) => format!("{v} µs not held"),
            }
        )?;
        for line in &rt.refused {
            writeln!(w, "  refused: {line}")?;
        }
        for line in &rt.notes {
            writeln!(w, "  note: {line}")?;
        }
    }
    if let Some(d) = &r.daemons {
        for (name, dr) in [("plant", &d.plant), ("controller", &d.controller)] {
            writeln!(
                w,
                "{name}-daemon: {}, CPU {} ({:.2} s user, {:.2} s system), {} rows",
                dr.exit,
                dr.cpu_pct
                    .map_or("-".to_string(), |p| format!("{p:.1} % of a core")),
                dr.cpu_s.user,
                dr.cpu_s.system,
                dr.ticks
            )?;
        }
    }
    match r.faults.as_deref() {
        None => {}
        Some([]) => writeln!(w, "faults: none")?,
        Some(faults) => {
            for f in faults {
                writeln!(
                    w,
                    "fault {}: {} times from tick {} (t = {} s){}",
                    f.kind,
                    f.count,
                    f.first_tick,
                    f.first_t_s,
                    if f.detail.is_empty() {
                        String::new()
                    } else {
                        format!(": {}", f.detail)
                    }
                )?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::report::{OutputStats, Report};

    #[test]
    fn summary_names_the_method_and_compares_with_the_spec() {
        let r = Report {
            schema_version: crate::runner::report::SCHEMA_VERSION,
            mode: "sim".into(),
            example: Some("example1".into()),
            config: "example1".into(),
            name: "example1".into(),
            method: "semi-implicit".into(),
            period_s: 0.001,
            duration_s: 20.0,
            ticks: 20000,
            ticks_run: 20000,
            window_s: [10.0, 20.0],
            bounded: true,
            bound: 1e6,
            outputs: vec![OutputStats {
                name: "y1".into(),
                max_abs_err: Some(0.0641),
                rms_err: Some(0.0206),
            }],
            observer: None,
            commands: vec![],
            aborted: None,
            wall_time_s: Some(0.5),
            latency_ns: None,
            late_commands: None,
            overruns: None,
            rt: None,
            faults: None,
            loop_name: None,
            wait: None,
            transport: None,
            daemons: None,
        };
        let mut out = Vec::new();
        write_summary(&mut out, &r).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.contains("method semi-implicit, T = 1ms, 20s"),
            "{text}"
        );
        assert!(text.contains("0.0641") && text.contains("0.0640"), "{text}");
        assert!(text.contains("bounded: yes"), "{text}");
    }
}
