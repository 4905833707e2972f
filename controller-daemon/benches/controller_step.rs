//! Criterion benchmark of one `Controller::step` at T = 1 ms (issue 2, performance).
//!
//! For Examples 1 and 2 with both methods, and Example 3 with Rosenbrock. Each benchmark first
//! records the measured outputs y_k of a 20 s closed loop with the plant (fuzzloop-plant), then
//! times the controller alone replaying them in order, so that it sees the states of a real run;
//! at the end of the record it is reset to its initial state (one reset per 20 000 steps).
//!
//! Run: `cargo bench -p fuzzloop-controller` (report the medians; targets for Examples 1 and 2:
//! semi-implicit <= 5 µs, Rosenbrock <= 50 µs).

use criterion::{Criterion, criterion_group, criterion_main};
use fuzzloop_controller::config::{
    ControllerSection, MethodChoice, ReferenceSection, build_params,
};
use fuzzloop_law::{Controller, ControllerParams};
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;
use std::hint::black_box;

const PERIOD: f64 = 1e-3;

fn setup(ex: usize, method: MethodChoice) -> (ControllerParams, Vec<Vec<f64>>) {
    let text = match ex {
        1 => include_str!("../../configs/example1.toml"),
        2 => include_str!("../../configs/example2.toml"),
        _ => include_str!("../../configs/example3.toml"),
    };
    let mut f = ConfigFile::<ControllerSection, ReferenceSection, PlantSection>::from_toml(text)
        .expect("example config");
    f.controller.method = method;
    let p = build_params(&f.controller, &f.reference).expect("example params");
    let mut ctl = Controller::new(&p, PERIOD).expect("controller");
    let mut sim = build_plant(&f.plant).expect("plant");
    let n = ctl.n();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut record = Vec::with_capacity(20_000);
    for k in 0..20_000 {
        let t = k as f64 * PERIOD;
        sim.output(&mut y);
        record.push(y.clone());
        ctl.step(t, &y, &mut v).expect("closed loop runs");
        sim.advance(t, PERIOD, &v, &mut u);
    }
    (p, record)
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller_step");
    for (ex, method, name) in [
        (1, MethodChoice::SemiImplicit, "semi-implicit"),
        (1, MethodChoice::Rosenbrock, "rosenbrock"),
        (2, MethodChoice::SemiImplicit, "semi-implicit"),
        (2, MethodChoice::Rosenbrock, "rosenbrock"),
        (3, MethodChoice::Rosenbrock, "rosenbrock"),
    ] {
        let (p, record) = setup(ex, method);
        let mut ctl = Controller::new(&p, PERIOD).expect("controller");
        let mut v = vec![0.0; ctl.n()];
        let mut k = 0usize;
        group.bench_function(format!("example{ex}/{name}"), |b| {
            b.iter(|| {
                if k == record.len() {
                    k = 0;
                    ctl.reset();
                }
                let t = k as f64 * PERIOD;
                ctl.step(black_box(t), black_box(&record[k]), &mut v)
                    .expect("step");
                k += 1;
                black_box(&v);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
