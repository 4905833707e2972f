//! Criterion benchmark of one `Controller::step` as the system grows (issue 16): n chains of m
//! integrators (`fuzzloop_controller::chain`, the paper's FLS layout, the last FLS reading every
//! x̂), n ∈ {1, 2, 4, 8}, m ∈ {2, 3, 4}, T = 1 ms, with Rosenbrock and, where the stiffness check
//! allows it, semi-implicit.
//!
//! As `controller_step.rs`: each benchmark first records the outputs y_k of a 2 s closed loop with
//! the generated chain plant, then times the controller alone replaying them in order (reset at
//! the end of the record). Should the closed loop leave its bound (none does with the generated
//! designs: the m = 4 chains have their own, `chain::design`), controller and plant are reset
//! there and the record goes on, and the replay resets the controller where a step fails: the
//! figure would then be the cost of steps near the initial state. `fuzzloop bench` runs the
//! same configs in a virtual loop for the compute p99 and the real loop's late commands
//! (docs/payload-and-size.md).
//!
//! Run: `cargo bench -p fuzzloop-controller --bench system_size` (a filter such as `n8` narrows
//! it). `FUZZLOOP_SIZES=n1-m2,n8-m4` picks the sizes.

use criterion::{Criterion, criterion_group, criterion_main};
use fuzzloop_controller::chain::{ChainSize, chain_config};
use fuzzloop_controller::config::{ControllerSection, ReferenceSection, build_params};
use fuzzloop_law::{Controller, ControllerParams};
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;
use std::hint::black_box;
use std::time::Duration;

const PERIOD: f64 = 1e-3;
const RECORD: usize = 2_000;

/// The params of `size` with `method`, and the outputs of a closed loop (reset where it leaves
/// its bound); `None` where the method is refused (semi-implicit failing the stiffness check).
fn setup(size: ChainSize, method: &str) -> Option<(ControllerParams, Vec<Vec<f64>>)> {
    let text = chain_config(size, "1ms", "2s", method);
    let f = ConfigFile::<ControllerSection, ReferenceSection, PlantSection>::from_toml(&text)
        .expect("a generated config parses");
    let p = build_params(&f.controller, &f.reference).expect("a generated config validates");
    let mut ctl = Controller::new(&p, PERIOD).ok()?;
    let mut sim = build_plant(&f.plant).expect("plant");
    let n = ctl.n();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut record = Vec::with_capacity(RECORD);
    for k in 0..RECORD {
        let t = k as f64 * PERIOD;
        sim.output(&mut y);
        record.push(y.clone());
        let ok = ctl.step(t, &y, &mut v).is_ok()
            && ctl.state().iter().all(|x| x.is_finite() && x.abs() < 1e6);
        if ok {
            sim.advance(t, PERIOD, &v, &mut u);
        } else {
            ctl.reset();
            sim = build_plant(&f.plant).expect("plant");
        }
    }
    Some((p, record))
}

fn sizes() -> Vec<ChainSize> {
    let all: Vec<ChainSize> = [1, 2, 4, 8]
        .into_iter()
        .flat_map(|n| [2, 3, 4].into_iter().map(move |m| ChainSize::new(n, m)))
        .collect();
    match std::env::var("FUZZLOOP_SIZES") {
        Ok(list) if !list.is_empty() => all
            .into_iter()
            .filter(|s| list.split(',').any(|k| k == s.key()))
            .collect(),
        _ => all,
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("system_size");
    group
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20);
    for size in sizes() {
        for method in ["semi-implicit", "rosenbrock"] {
            let Some((p, record)) = setup(size, method) else {
                eprintln!(
                    "{}/{method}: refused by the stiffness check, skipped",
                    size.key()
                );
                continue;
            };
            let mut ctl = Controller::new(&p, PERIOD).expect("controller");
            let mut v = vec![0.0; ctl.n()];
            let mut k = 0usize;
            group.bench_function(format!("{}/{method}", size.key()), |b| {
                b.iter(|| {
                    if k == record.len() {
                        k = 0;
                        ctl.reset();
                    }
                    let t = k as f64 * PERIOD;
                    if ctl
                        .step(black_box(t), black_box(&record[k]), &mut v)
                        .is_err()
                    {
                        ctl.reset();
                    }
                    k += 1;
                    black_box(&v);
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
