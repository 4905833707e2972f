//! Exploratory runs that print closed-loop figures (`cargo test --test explore -- --ignored --nocapture`).
mod common;
use common::*;
use fuzzloop_controller::config::MethodChoice;

#[test]
#[ignore]
fn print_figures() {
    let which: Vec<usize> = std::env::var("EX")
        .ok()
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![1, 2]);
    let periods: Vec<f64> = std::env::var("PER")
        .ok()
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![1e-3]);
    let methods = match std::env::var("METH").as_deref() {
        Ok("r") => vec![MethodChoice::Rosenbrock],
        Ok("s") => vec![MethodChoice::SemiImplicit],
        _ => vec![MethodChoice::SemiImplicit, MethodChoice::Rosenbrock],
    };
    let sub: Option<usize> = std::env::var("SUB").ok().map(|s| s.parse().unwrap());
    for &ex in &which {
        for &m in &methods {
            for &p in &periods {
                let f = example(ex);
                let par = params(ex, Some(m), sub);
                let t0 = std::time::Instant::now();
                let s = run_loop(
                    &par,
                    &f.plant,
                    &LoopOpts {
                        period: p,
                        ..Default::default()
                    },
                );
                println!(
                    "ex{ex} {m:?} T={p}: max {:?} rms {:?} obs {:?} vmax {:?} vpeak {:?} smax {:.3e} aborted {:?} ({:.2?})",
                    s.max_err,
                    s.rms_err,
                    s.obs_err,
                    s.v_max,
                    s.v_peak,
                    s.state_max,
                    s.aborted,
                    t0.elapsed()
                );
            }
        }
    }
}

#[test]
#[ignore]
fn trace_run() {
    use fuzzloop_controller::control::Controller;
    use fuzzloop_plant::plant::PlantSim;
    let ex: usize = std::env::var("EX")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(2);
    let m = match std::env::var("METH").as_deref() {
        Ok("s") => MethodChoice::SemiImplicit,
        _ => MethodChoice::Rosenbrock,
    };
    let period: f64 = std::env::var("PER")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(1e-3);
    let every: f64 = std::env::var("EVERY")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.25);
    let until: f64 = std::env::var("UNTIL")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(20.0);
    let f = example(ex);
    let par = params(ex, Some(m), None);
    let mut sim = PlantSim::from_section(&f.plant).unwrap();
    let mut ctl = Controller::new(&par, period).unwrap();
    let n = ctl.n();
    let (mut y, mut yr, mut v, mut u, mut vl, mut g) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    );
    let ticks = (until / period).round() as usize;
    let stride = (every / period).round().max(1.0) as usize;
    let mut emax = vec![0.0f64; n];
    let mut vmax = vec![0.0f64; n];
    for k in 0..ticks {
        let t = k as f64 * period;
        sim.output(&mut y);
        ctl.reference(t, &mut yr);
        ctl.law_command(t, &y, &mut vl, &mut g);
        ctl.step(t, &y, &mut v).unwrap();
        for i in 0..n {
            emax[i] = emax[i].max((y[i] - yr[i]).abs());
            vmax[i] = vmax[i].max(v[i].abs());
        }
        if k % stride == 0 {
            let st = ctl.state();
            let eps: Vec<f64> = par
                .subsystems()
                .iter()
                .map(|s| st[s.eps_offset()])
                .collect();
            println!(
                "t={t:.3} emax={emax:.4?} vmax={vmax:.3?} v={v:.3?} vlaw={vl:.3?} G={g:.3?} eps={eps:.4?} xh={:.3?} x={:.3?}",
                ctl.xhat(),
                sim.state()
            );
            emax.iter_mut().for_each(|e| *e = 0.0);
            vmax.iter_mut().for_each(|e| *e = 0.0);
        }
        sim.advance(t, period, &v, &mut u);
    }
}

#[test]
#[ignore]
fn scan_example3() {
    use fuzzloop_controller::config::build_params;
    let base = example_text(3).to_string();
    let variants: Vec<Vec<(&str, &str)>> = vec![
        vec![
            ("gamma_bar = 2.0", "gamma_bar = 6.0"),
            ("k = [12.0, 48.0, 64.0]", "k = [15.0, 75.0, 125.0]"),
        ],
        vec![
            ("c = [2.0, 3.0, 4.0]", "c = [3.0, 3.0, 4.0]"),
            ("gamma_bar = 2.0", "gamma_bar = 6.0"),
        ],
        vec![
            ("c = [2.0, 3.0, 4.0]", "c = [3.0, 3.0, 4.0]"),
            ("gamma_bar = 2.0", "gamma_bar = 6.0"),
            ("k = [12.0, 48.0, 64.0]", "k = [15.0, 75.0, 125.0]"),
        ],
    ];
    for v in variants {
        let mut text = base.clone();
        for (a, b) in &v {
            text = text.replacen(a, b, 1);
        }
        let f = File::from_toml(&text).unwrap();
        let par = build_params(&f.controller, &f.reference).unwrap();
        let s = run_loop(&par, &f.plant, &LoopOpts::default());
        println!(
            "{v:?}: max {:.4?} rms {:.4?} obs {:.3?} vmax {:.2?} vpeak {:.1?} aborted {:?}",
            s.max_err, s.rms_err, s.obs_err, s.v_max, s.v_peak, s.aborted
        );
    }
}

#[test]
#[ignore]
fn trajectory_diffs() {
    for ex in [1usize, 2] {
        let f = example(ex);
        let fine = run_loop(
            &params(ex, None, None),
            &f.plant,
            &LoopOpts {
                period: 1e-4,
                sample_every: 100,
                ..Default::default()
            },
        );
        for (m, sub) in [
            (MethodChoice::SemiImplicit, None),
            (MethodChoice::Rosenbrock, None),
        ] {
            let s = run_loop(
                &params(ex, Some(m), sub),
                &f.plant,
                &LoopOpts {
                    period: 1e-3,
                    sample_every: 10,
                    ..Default::default()
                },
            );
            for i in 0..2 {
                let d = s.y_trace[i]
                    .iter()
                    .zip(fine.y_trace[i].iter())
                    .enumerate()
                    .filter(|(k, _)| *k >= 200)
                    .map(|(_, (a, b))| (a - b).abs())
                    .fold(0.0f64, f64::max);
                let d01 = s.y_trace[i]
                    .iter()
                    .zip(fine.y_trace[i].iter())
                    .enumerate()
                    .filter(|(k, _)| *k >= 10)
                    .map(|(_, (a, b))| (a - b).abs())
                    .fold(0.0f64, f64::max);
                println!(
                    "ex{ex} {m:?} y{}: max diff after 2 s {d:.4}, after 0.1 s {d01:.4}",
                    i + 1
                );
            }
        }
    }
}

#[test]
#[ignore]
fn ex3_varsigma() {
    use fuzzloop_controller::config::build_params;
    let vs = std::env::var("VS").unwrap_or("0.01".into());
    for m in ["semi-implicit", "rosenbrock"] {
        let text = example_text(3)
            .replacen("varsigma = 0.1", &format!("varsigma = {vs}"), 1)
            .replacen("method = \"auto\"", &format!("method = \"{m}\""), 1);
        let f = File::from_toml(&text).unwrap();
        let par = build_params(&f.controller, &f.reference).unwrap();
        let s = run_loop(&par, &f.plant, &LoopOpts::default());
        println!(
            "ς={vs} {m}: max {:.4?} rms {:.4?} vmax {:.2?} vpeak {:.1?} aborted {:?}",
            s.max_err, s.rms_err, s.v_max, s.v_peak, s.aborted
        );
    }
}
