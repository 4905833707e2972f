//! Shared helpers of the integration tests: the example configs, and the closed loop of a
//! `Controller` with a `fuzzloop_models::PlantSim` at a fixed period.

use fuzzloop_controller::config::{
    ControllerSection, MethodChoice, ReferenceSection, build_params,
};
use fuzzloop_law::{Controller, ControllerParams};
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;

/// The full config type the tests parse.
pub type File = ConfigFile<ControllerSection, ReferenceSection, PlantSection>;

/// `configs/exampleN.toml`.
pub fn example_text(n: usize) -> &'static str {
    match n {
        1 => include_str!("../../configs/example1.toml"),
        2 => include_str!("../../configs/example2.toml"),
        _ => include_str!("../../configs/example3.toml"),
    }
}

/// The parsed example config.
pub fn example(n: usize) -> File {
    File::from_toml(example_text(n)).expect("example config parses")
}

/// The example's parameters with an optional method / substeps override.
pub fn params(n: usize, method: Option<MethodChoice>, substeps: Option<usize>) -> ControllerParams {
    let mut f = example(n);
    if let Some(m) = method {
        f.controller.method = m;
    }
    if substeps.is_some() {
        f.controller.substeps = substeps;
    }
    build_params(&f.controller, &f.reference).expect("example config validates")
}

/// What a closed-loop run measured.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// max |y_i - y_{i,r}| over the tail window.
    pub max_err: Vec<f64>,
    /// RMS of y_i - y_{i,r} over the tail window.
    pub rms_err: Vec<f64>,
    /// max |x - x̂| per state over the tail window.
    pub obs_err: Vec<f64>,
    /// max |v_i| over [v_from, end].
    pub v_max: Vec<f64>,
    /// max |v_i| over the whole run.
    pub v_peak: Vec<f64>,
    /// max |state| of the controller over the run.
    pub state_max: f64,
    /// max |x| of the plant over the run.
    pub plant_max: f64,
    /// y_i(t) sampled every `sample_every` ticks.
    pub y_trace: Vec<Vec<f64>>,
    /// The error, if the run stopped.
    pub aborted: Option<String>,
}

/// Options of [`run_loop`].
#[derive(Debug, Clone)]
pub struct LoopOpts {
    /// Period T in seconds.
    pub period: f64,
    /// Horizon in seconds.
    pub duration: f64,
    /// The tail window starts here.
    pub tail_from: f64,
    /// v_max is taken from here.
    pub v_from: f64,
    /// Plant RK4 substeps per tick (None: the config's).
    pub plant_substeps: Option<usize>,
    /// Record y every this many ticks (0: never).
    pub sample_every: usize,
    /// The run stops if a state exceeds this.
    pub bound: f64,
}

impl Default for LoopOpts {
    fn default() -> Self {
        LoopOpts {
            period: 1e-3,
            duration: 20.0,
            tail_from: 10.0,
            v_from: 5.0,
            plant_substeps: None,
            sample_every: 0,
            bound: 1e6,
        }
    }
}

/// Runs the closed loop: per tick k, t_k = k·T; y_k = plant output; controller.step(t_k, y_k, v);
/// plant.advance(t_k, T, v, u).
pub fn run_loop(params: &ControllerParams, plant: &PlantSection, o: &LoopOpts) -> Summary {
    let mut plant = plant.clone();
    if let Some(n) = o.plant_substeps {
        plant.substeps = n;
    }
    let mut sim = build_plant(&plant).expect("plant builds");
    let mut ctl = Controller::new(params, o.period).expect("controller builds");
    let n = ctl.n();
    let nx = sim.state_len();
    let ticks = (o.duration / o.period).round() as usize;
    let mut y = vec![0.0; n];
    let mut yr = vec![0.0; n];
    let mut v = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut s = Summary {
        max_err: vec![0.0; n],
        rms_err: vec![0.0; n],
        obs_err: vec![0.0; nx],
        v_max: vec![0.0; n],
        v_peak: vec![0.0; n],
        y_trace: vec![Vec::new(); n],
        ..Default::default()
    };
    let mut count = 0usize;
    for k in 0..ticks {
        let t = k as f64 * o.period;
        sim.output(&mut y);
        ctl.reference(t, &mut yr);
        let tail = t >= o.tail_from - 1e-12;
        if tail {
            count += 1;
            for i in 0..n {
                let e = y[i] - yr[i];
                s.max_err[i] = s.max_err[i].max(e.abs());
                s.rms_err[i] += e * e;
            }
            for (q, (x, xh)) in sim.state().iter().zip(ctl.xhat()).enumerate() {
                s.obs_err[q] = s.obs_err[q].max((x - xh).abs());
            }
        }
        if o.sample_every > 0 && k % o.sample_every == 0 {
            for i in 0..n {
                s.y_trace[i].push(y[i]);
            }
        }
        if let Err(e) = ctl.step(t, &y, &mut v) {
            s.aborted = Some(e.to_string());
            break;
        }
        for i in 0..n {
            s.v_peak[i] = s.v_peak[i].max(v[i].abs());
            if t >= o.v_from - 1e-12 {
                s.v_max[i] = s.v_max[i].max(v[i].abs());
            }
        }
        let cmax = ctl.state().iter().fold(0.0f64, |a, x| a.max(x.abs()));
        s.state_max = s.state_max.max(cmax);
        sim.advance(t, o.period, &v, &mut u);
        let pmax = sim.state().iter().fold(0.0f64, |a, x| a.max(x.abs()));
        s.plant_max = s.plant_max.max(pmax);
        if !(cmax <= o.bound && pmax <= o.bound) {
            s.aborted = Some(format!(
                "unbounded at t = {t}: controller {cmax}, plant {pmax}"
            ));
            break;
        }
    }
    for r in s.rms_err.iter_mut() {
        *r = (*r / count.max(1) as f64).sqrt();
    }
    s
}
