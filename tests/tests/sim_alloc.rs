//! The hot paths allocate nothing: a counting global allocator (per thread, so that the test
//! harness's other threads do not count) around 1000 plant advances, and around the whole
//! closed loop (controller step + plant advance + recording): the number of allocations of
//! `simulate` must not depend on the number of ticks.

use fuzzloop_plant::config::build_plant;
use fuzzloop_rt::alloc_count::{CountingAllocator, thread_allocations};
use fuzzloop_tests::example;
use fuzzloop_tools::sim::{SimSettings, build_loop, simulate};
use std::time::Duration;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> u64 {
    thread_allocations()
}

#[test]
fn plant_advance_allocates_nothing() {
    for n in 1..=3u8 {
        let cfg = example(n);
        let mut plant = build_plant(&cfg.file.plant).unwrap();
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
        assert_eq!(
            allocations(),
            before,
            "example{n}: PlantSim::advance allocated"
        );
        assert!(plant.state().iter().all(|x| x.is_finite()));
    }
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
