//! `fuzzloop check-config FILE`: parse a config strictly, build the controller (and the simulated
//! plant, when the file has a `[plant]`) exactly as a run would, check that they fit together, and
//! print what was checked.
//!
//! A config without `[plant]` is a controller config for an external plant (issue 5): it is
//! checked as `controller-daemon` and `fuzzloop run --plant external` read it, and the output says
//! what the plant must announce in its descriptor (outputs, inputs, period).

use crate::sim::{FullConfig, build_loop, load_path};
use fuzzloop_controller::config::{
    ControllerSection, ReferenceSection, build_controller as controller_at, build_params,
};
use fuzzloop_law::Controller;
use fuzzloop_rt::config::{ConfigError, ConfigFile, SafeCommand};
use fuzzloop_rt::duration::format_duration;
use std::io::{self, Write};
use std::path::Path;

/// A config as the controller side reads it: every section but `[plant]` typed, `[plant]`
/// optional and opaque (an external plant needs none).
pub type ControllerConfig = ConfigFile<ControllerSection, ReferenceSection, Option<toml::Value>>;

fn list(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", items.join(", "))
}

/// Builds the controller of a controller-side config at its `run.period`. Errors name the field.
pub fn build_controller(f: &ControllerConfig) -> Result<Controller, ConfigError> {
    let params = build_params(&f.controller, &f.reference)?;
    controller_at(&params, f.run.period.as_secs_f64())
}

/// Checks the config at `path` and writes the checked parameters to `w`. A bad config is a
/// [`ConfigError`] naming the field; `Ok` means a run would start with these parameters.
pub fn check_config<W: Write>(
    path: &Path,
    w: &mut W,
) -> Result<Result<(), ConfigError>, io::Error> {
    let ctl = match ControllerConfig::from_path(path) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    // The transport, as the daemons resolve it (fuzzloop-rt does not know the transports).
    if let Err(e) = fuzzloop_node::node::loop_transport(&ctl.loop_) {
        return Ok(Err(e));
    }
    if ctl.plant.is_none() {
        let c = match build_controller(&ctl) {
            Ok(c) => c,
            Err(e) => return Ok(Err(e)),
        };
        write_common(w, &ctl, path, &c)?;
        let n = c.n();
        writeln!(
            w,
            "[plant]      none: this is a controller config for an external plant (`fuzzloop run --plant external`, `controller-daemon`)"
        )?;
        writeln!(
            w,
            "ok: the plant must announce protocol version {}, {n} outputs, {n} inputs and period_ns = {} on loop `{}` (PROTOCOL.md)",
            fuzzloop_protocol::PROTOCOL_VERSION,
            ctl.run.period.as_nanos(),
            ctl.loop_.name
        )?;
        return Ok(Ok(()));
    }
    let cfg = match load_path(path) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let lp = match build_loop(&cfg.file, cfg.file.run.period.as_secs_f64()) {
        Ok(lp) => lp,
        Err(e) => return Ok(Err(e)),
    };
    write_checked(w, &cfg.file, path, &lp)?;
    Ok(Ok(()))
}

fn write_common<W: Write, P>(
    w: &mut W,
    f: &ConfigFile<ControllerSection, ReferenceSection, P>,
    path: &Path,
    c: &Controller,
) -> io::Result<()> {
    let run = &f.run;
    writeln!(w, "config {} (name \"{}\")", path.display(), f.name)?;
    if let Some(d) = &f.description {
        writeln!(w, "  {}", d.trim())?;
    }
    writeln!(
        w,
        "[run]        period {}, duration {} ({} ticks), bound {:e}{}",
        format_duration(run.period),
        format_duration(run.duration),
        run.ticks(),
        run.bound,
        if run.lockstep { ", lockstep" } else { "" }
    )?;
    let l = &f.loop_;
    writeln!(
        w,
        "[loop]       name {}, transport {}, plant core {}, controller core {}, wait {}, spin window {}, command deadline {} T, fifo priority {}, mlockall {}, PM QoS {}, timer slack {}, watchdog {} ticks, safe command {}",
        l.name,
        l.transport,
        l.plant_core,
        l.controller_core,
        l.wait,
        format_duration(l.spin_window),
        l.command_deadline,
        l.fifo_priority
            .map_or("none".to_string(), |p| p.to_string()),
        l.mlockall,
        l.pm_qos_us,
        format_duration(l.timer_slack),
        l.watchdog_ticks,
        match l.safe_command {
            SafeCommand::Zero => "zero".to_string(),
            SafeCommand::Ramp { ramp } => format!("ramp to zero over {}", format_duration(ramp)),
        }
    )?;
    let p = c.params();
    writeln!(w, "[reference]")?;
    for (i, r) in p.reference().outputs.iter().enumerate() {
        let mut s = format!("{}", r.offset);
        for sine in &r.sines {
            s += &format!(
                " + {} sin({} t + {})",
                sine.amplitude, sine.omega, sine.phase
            );
        }
        writeln!(w, "  y{}r(t) = {s}", i + 1)?;
    }
    writeln!(
        w,
        "[controller] method {}, substeps {}, {} subsystems, {} states (x̂, θ, ε̂), period {}",
        c.method(),
        c.substeps(),
        c.n(),
        p.n_state(),
        format_duration(run.period)
    )?;
    for (i, s) in p.subsystems().iter().enumerate() {
        writeln!(
            w,
            "  subsystem {}: order {}, k {} (Hurwitz), c {}, gamma_bar {}, sigma_bar {}, varsigma {}, tau {}, xhat0 {}, eps_hat0 {}",
            i + 1,
            s.order(),
            list(s.k()),
            list(s.c()),
            s.gamma_bar(),
            s.sigma_bar(),
            s.varsigma(),
            s.tau(),
            list(s.xhat0()),
            s.eps_hat0()
        )?;
        for j in 1..=s.order() {
            match s.step_fls(j) {
                Some(st) => {
                    let inputs: Vec<String> = st
                        .inputs()
                        .iter()
                        .map(|(a, b)| format!("xh{}{}", a + 1, b + 1))
                        .collect();
                    writeln!(
                        w,
                        "    step {j}: FLS over [{}], {} rules, gamma {}, sigma {}",
                        inputs.join(", "),
                        st.fls().n_rules(),
                        st.gamma(),
                        st.sigma()
                    )?;
                }
                None => writeln!(w, "    step {j}: no FLS")?,
            }
        }
    }
    Ok(())
}

fn write_checked<W: Write>(
    w: &mut W,
    f: &FullConfig,
    path: &Path,
    lp: &crate::sim::ClosedLoop,
) -> io::Result<()> {
    write_common(w, f, path, &lp.controller)?;
    let pl = &lp.plant;
    writeln!(
        w,
        "[plant]      model {}, orders {:?}, x0 {}, RK4 substeps {}",
        pl.model().name(),
        pl.orders(),
        list(pl.x0()),
        pl.substeps()
    )?;
    for (i, d) in pl.dead_zones().iter().enumerate() {
        writeln!(
            w,
            "  dead zone {}: m_r {}, m_l {}, b_r {}, b_l {}",
            i + 1,
            d.m_r,
            d.m_l,
            d.b_r,
            d.b_l
        )?;
    }
    writeln!(
        w,
        "ok: the plant's orders {:?} equal the controller's",
        pl.orders()
    )
}
