//! The plant's per-tick path allocates nothing: the real-time and the lockstep loop run against an
//! in-memory transport (a controller that answers every sample at once) under a counting global
//! allocator, armed only on the loop's thread and only while the loop runs.
//!
//! The transport here is a test double of the seam (`fuzzloop_tests::plant_loop::MemController`), not an IPC test.

use fuzzloop_node::LoopEnd;
use fuzzloop_rt::alloc_count::thread_allocations;
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_tests::plant_loop::{MemController, plant_loop};

fn armed<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = thread_allocations();
    let r = f();
    (r, thread_allocations() - before)
}

#[test]
fn the_plant_loops_allocate_nothing_per_tick() {
    let stop = Shutdown::manual();

    // Lockstep: 1500 ticks (one status update; the open loop with this constant command
    // leaves the plant's bound after 1.6 s).
    let (mut role, mut lp) = plant_loop(1_500, WaitStrategy::Blocking);
    let mut t = MemController::answering([0.5, -0.5]);
    let (end, allocations) = armed(|| role.run_lockstep(&mut t, &mut lp, &stop).unwrap());
    assert_eq!(end, LoopEnd::Finished);
    assert_eq!(allocations, 0, "lockstep allocated");
    assert_eq!(
        (lp.rows.len(), t.outputs, t.telemetry),
        (1_500, 1_500, 1_500)
    );
    assert_eq!(lp.late_commands, 0);

    // Real time at 1 kHz for 1.2 s, every wait strategy.
    for wait in [
        WaitStrategy::Spin,
        WaitStrategy::Predict,
        WaitStrategy::Blocking,
    ] {
        let (mut role, mut lp) = plant_loop(1_200, wait);
        let mut t = MemController::answering([0.5, -0.5]);
        let first = fuzzloop_rt::clock::monotonic_ns() + 2_000_000;
        let (end, allocations) =
            armed(|| role.run_realtime(&mut t, &mut lp, first, &stop).unwrap());
        assert_eq!(end, LoopEnd::Finished, "{wait}");
        assert_eq!(allocations, 0, "{wait}: the real-time loop allocated");
        assert_eq!(lp.rows.len(), 1_200, "{wait}");
        // Every tick that was not skipped published a sample and had its answer; when the
        // ticker skipped past the last tick, one more sample (seq 1200, flagged last) told the
        // controller the run was over.
        let after_the_end = u64::from(t.last_seq == Some(1_200));
        assert_eq!(t.outputs, 1_200 - lp.overruns + after_the_end, "{wait}");
        assert_eq!(lp.late_commands, 0, "{wait}");
    }
}
