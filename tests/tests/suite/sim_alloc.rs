//! The hot paths allocate nothing: a counting global allocator (per thread, so that the test
//! harness's other threads do not count) around 1000 plant advances, and around the whole
//! closed loop (controller step + plant advance + recording): the number of allocations of
//! `simulate` must not depend on the number of ticks. The `expr` plant (issue 17) is held to the
//! same: its shipped configs, and an equation at the operand limit (`MAX_OPERANDS`, the most exmex
//! evaluates on its stack).

use fuzzloop_models::{DeadZone, ExprPlant, ExprSpec, ExprSubsystem, MAX_OPERANDS, PlantSim};
use fuzzloop_plant::config::build_plant;
use fuzzloop_rt::alloc_count::thread_allocations;
use fuzzloop_tests::example;
use fuzzloop_tools::sim::{SimSettings, build_loop, simulate};
use std::time::Duration;

fn allocations() -> u64 {
    thread_allocations()
}

#[test]
fn plant_advance_allocates_nothing() {
    for n in 1..=3u8 {
        let cfg = example(n);
        let plant = build_plant(&cfg.file.plant).unwrap();
        assert_advance_allocates_nothing(plant, &format!("example{n}"));
    }
}

#[test]
fn the_expr_plant_advances_without_allocating() {
    let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/");
    for name in ["example1-expr", "example2-expr", "mixed-order-expr"] {
        let cfg =
            fuzzloop_tools::sim::load_path(std::path::Path::new(&format!("{configs}{name}.toml")))
                .unwrap();
        assert_advance_allocates_nothing(build_plant(&cfg.file.plant).unwrap(), name);
    }
    // One equation of exactly MAX_OPERANDS operands (x11 and numbers), one of many functions.
    // x'_11 = x12 + (0.001 sin(Σ (k + 1.5) x11) - x12): 2 + 28 + 2 operands.
    let long = (0..(MAX_OPERANDS - 4) / 2)
        .map(|k| format!("{}.5*x11", k + 1))
        .collect::<Vec<_>>()
        .join(" + ");
    let spec = ExprSpec {
        constants: vec![],
        subsystems: vec![ExprSubsystem {
            f: vec![
                "0".into(),
                "sin(cos(tanh(atan2(x11, max(x12, 1))^2)))*exp(-abs(x12)) - t".into(),
            ],
            d: Some(vec![format!("0.001*sin({long}) - x12"), "0".into()]),
            g: None,
        }],
    };
    let model = ExprPlant::new(&spec).unwrap();
    let sim = PlantSim::new(
        Box::new(model),
        vec![0.1, 0.2],
        vec![DeadZone::IDENTITY],
        10,
    );
    assert_advance_allocates_nothing(sim.unwrap(), "the longest equation");
}

fn assert_advance_allocates_nothing(mut plant: PlantSim, what: &str) {
    let m = plant.n_inputs();
    let (mut v, mut u, mut y) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    let before = allocations();
    for k in 0..1000 {
        let t = k as f64 * 1e-3;
        plant.output(&mut y);
        for (i, vi) in v.iter_mut().enumerate() {
            *vi = 3.0 * (t + i as f64).sin();
        }
        plant.advance(t, 1e-3, &v, &mut u);
    }
    plant.reset();
    assert_eq!(allocations(), before, "{what}: PlantSim::advance allocated");
    assert!(plant.state().iter().all(|x| x.is_finite()), "{what}");
}

#[test]
fn the_closed_loop_allocates_nothing_per_tick() {
    for n in 1..=3u8 {
        let cfg = example(n);
        let count = |duration_ms: u64| {
            let mut lp = build_loop(&cfg.file, 1e-3).unwrap();
            let settings = SimSettings::new(
                &cfg.file,
                Some(Duration::from_millis(1)),
                Some(Duration::from_millis(duration_ms)),
            )
            .unwrap();
            let before = allocations();
            let run = simulate(&mut lp, &settings);
            let used = allocations() - before;
            assert!(run.aborted.is_none(), "example{n}: {:?}", run.aborted);
            assert_eq!(run.trace.len() as u64, duration_ms);
            used
        };
        let short = count(100);
        let long = count(1100);
        assert_eq!(
            short,
            long,
            "example{n}: 1000 more ticks made {} more allocations",
            long as i64 - short as i64
        );
    }
}
