//! Criterion benchmark of the plant's step (issue 17): the `expr` plant against the built-in Rust
//! model of the same system, for the paper's Examples 1 and 2.
//!
//! `advance` is one control period, `PlantSim::advance` at T = 1 ms with the configs' 10 RK4
//! substeps (40 evaluations of the vector field); `derivative` is one evaluation of
//! `Plant::derivative`. The state is driven along a 20 s closed-loop-like path (the command a sine),
//! reset every 20 000 periods, so that the models see moving, realistic values.
//!
//! Run: `cargo bench -p fuzzloop-plant --bench plant_step` (report the medians; aim: expr <= 3x
//! the Rust model).

use criterion::{Criterion, criterion_group, criterion_main};
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;
use std::hint::black_box;

const PERIOD: f64 = 1e-3;

fn plant(text: &str) -> fuzzloop_models::PlantSim {
    let f = ConfigFile::<toml::Value, toml::Value, PlantSection>::from_toml(text).expect("config");
    build_plant(&f.plant).expect("plant")
}

fn bench(c: &mut Criterion) {
    let configs = [
        ("example1/rust", include_str!("../../configs/example1.toml")),
        (
            "example1/expr",
            include_str!("../../configs/example1-expr.toml"),
        ),
        ("example2/rust", include_str!("../../configs/example2.toml")),
        (
            "example2/expr",
            include_str!("../../configs/example2-expr.toml"),
        ),
    ];
    let mut group = c.benchmark_group("plant_advance");
    for (name, text) in configs {
        let mut sim = plant(text);
        let n = sim.n_inputs();
        let (mut v, mut u) = (vec![0.0; n], vec![0.0; n]);
        let mut k = 0usize;
        group.bench_function(name, |b| {
            b.iter(|| {
                if k == 20_000 {
                    k = 0;
                    sim.reset();
                }
                let t = k as f64 * PERIOD;
                for (i, vi) in v.iter_mut().enumerate() {
                    *vi = 3.0 * (t + i as f64).sin();
                }
                sim.advance(black_box(t), PERIOD, black_box(&v), &mut u);
                k += 1;
                black_box(&u);
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("plant_derivative");
    for (name, text) in configs {
        let sim = plant(text);
        let model = sim.model();
        let len = model.state_len();
        let x: Vec<f64> = (0..len).map(|j| 0.3 + 0.1 * j as f64).collect();
        let u = vec![0.7; model.n_inputs()];
        let mut dx = vec![0.0; len];
        group.bench_function(name, |b| {
            b.iter(|| {
                model.derivative(black_box(0.5), black_box(&x), black_box(&u), &mut dx);
                black_box(&dx);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
