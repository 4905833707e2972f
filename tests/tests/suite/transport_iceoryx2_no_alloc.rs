//! What the iceoryx2 transport's per-tick calls allocate: once the ports are connected, a
//! thousand round trips (publish y, receive y, publish v with its notify, receive v, publish
//! telemetry, and the `spin`/`predict` waits) run under a counting global allocator armed on this
//! thread, over real iceoryx2 shared memory (both ends in this process, each with its own node).
//!
//! Receives, waits and notifies allocate nothing. Each *send* allocates exactly once, inside
//! iceoryx2 0.10: `Publisher::loan_uninit` wraps the loaned chunk's shared state in an `Rc`
//! (`SingleThreaded::new` in `ChunkMutSharedState::new`, 48 bytes), and 0.10 has no publish path
//! without a loan (`send_copy` loans too). The test pins that down: at most one allocation per
//! send, none anywhere else; if an iceoryx2 upgrade adds any, it fails.

use fuzzloop_rt::alloc_count::thread_allocations;
use std::time::Duration;

use fuzzloop_protocol::{Command, PlantOutput, Telemetry};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_transport::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport, WaitPlan};

#[test]
fn iceoryx2_round_trips_allocate_only_its_one_rc_per_send() {
    let tag = std::process::id();
    let root = std::env::temp_dir().join(format!("fzlna-{tag}"));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let prefix = format!("fzlna_{tag}_");
    let opts = Iceoryx2Options {
        loop_name: format!("noalloc-{tag}"),
        prefix: Some(prefix.clone()),
        root: Some(format!("{}/", root.display())),
        listen: false,
    };
    let mut plant = Iceoryx2Plant::open(&opts).unwrap();
    let mut controller = Iceoryx2Controller::open(&opts).unwrap();
    let clock = MonotonicClock;
    let y0 = PlantOutput {
        run_id: 1,
        n_outputs: 2,
        ..Default::default()
    };
    // Connect both directions (the first send of each publisher updates its connections).
    plant.publish_output(&y0).unwrap();
    assert_eq!(controller.receive_output().unwrap(), Some(y0));
    let c0 = Command {
        run_id: 1,
        n_inputs: 2,
        ..Default::default()
    };
    controller.publish_command(&c0).unwrap();
    assert_eq!(plant.receive_command().unwrap(), Some(c0));
    plant.publish_telemetry(&Telemetry::default()).unwrap();

    let spin = WaitPlan::new(WaitStrategy::Spin, Duration::ZERO);
    let predict = WaitPlan::new(WaitStrategy::Predict, Duration::from_micros(50));
    let before = thread_allocations();
    let mut ok = 0u64;
    for k in 1..=1_000u64 {
        let y = PlantOutput {
            seq: k,
            t_pub_ns: clock.now_ns(),
            ..y0
        };
        plant.publish_output(&y).unwrap();
        let now = clock.now_ns();
        let r = controller
            .wait_output(&clock, &predict, now, now + 1_000_000_000)
            .unwrap();
        let c = Command {
            seq: r.value.map_or(u64::MAX, |y| y.seq),
            ..c0
        };
        controller.publish_command(&c).unwrap();
        let now = clock.now_ns();
        let r = plant
            .wait_command(&clock, &spin, now, now + 1_000_000_000)
            .unwrap();
        plant
            .publish_telemetry(&Telemetry {
                seq: k,
                ..Default::default()
            })
            .unwrap();
        if r.value.map(|c| c.seq) == Some(k) {
            ok += 1;
        }
    }
    let allocations = thread_allocations() - before;
    assert_eq!(ok, 1_000);
    // Three sends per round trip (y, v, telemetry): iceoryx2's one Rc per loan, nothing else.
    assert!(
        allocations <= 3 * 1_000,
        "{allocations} allocations in 1000 round trips (3 sends each)"
    );
    drop(controller);
    drop(plant);
    let _ = std::fs::remove_dir_all(&root);
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
