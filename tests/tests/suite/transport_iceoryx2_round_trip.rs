//! The iceoryx2 transport over real shared memory, between two threads (a plant thread and a
//! controller thread, each with its own iceoryx2 node): every sample type makes the trip with
//! every field intact, the three wait strategies receive, a second plant on a loop is refused, and
//! no file of the test's iceoryx2 prefix or root is left behind.
//!
//! Every test has its own loop name, its own iceoryx2 prefix and its own root directory, so the
//! tests run in parallel with each other and with a loop a user has running.

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use fuzzloop_protocol::controller_to_plant::{COMMAND_FLAG_LAST, HELLO_ACCEPTED};
use fuzzloop_protocol::plant_to_controller::{DESCRIPTOR_FLAG_TELEMETRY, OUTPUT_FLAG_LAST};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_OUTPUTS, PROTOCOL_VERSION, PlantDescriptor, PlantOutput,
    ServiceNames, Telemetry, encode_name,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_transport::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport, TransportError, WaitPlan};

/// A test's isolated iceoryx2 world: loop name, prefix and root, removed (and checked) at the end.
struct World {
    opts: Iceoryx2Options,
    root: PathBuf,
    prefix: String,
}

impl World {
    fn new(test: &str) -> Self {
        let tag = format!("{}{}", std::process::id(), test.len());
        let prefix = format!("fzltr_{tag}_{test}_");
        let root = std::env::temp_dir().join(format!("fuzzloop-transport-{tag}-{test}"));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let opts = Iceoryx2Options {
            loop_name: format!("t-{test}"),
            prefix: Some(prefix.clone()),
            root: Some(format!("{}/", root.display())),
            listen: true,
        };
        World { opts, root, prefix }
    }

    /// Files left in /dev/shm with this prefix (iceoryx2's per-prefix `global_mgmt` file aside)
    /// and files (not directories) left under the root.
    fn leftovers(&self) -> Vec<String> {
        let mut left = Vec::new();
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            for e in dir.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(&self.prefix) && !name.ends_with(".global_mgmt") {
                    left.push(format!("/dev/shm/{name}"));
                }
            }
        }
        fn walk(p: &std::path::Path, left: &mut Vec<String>) {
            if let Ok(dir) = std::fs::read_dir(p) {
                for e in dir.flatten() {
                    let path = e.path();
                    if path.is_dir() {
                        walk(&path, left);
                    } else {
                        left.push(path.display().to_string());
                    }
                }
            }
        }
        walk(&self.root, &mut left);
        left
    }
}

impl Drop for World {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            for e in dir.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

fn descriptor(run_id: u64) -> PlantDescriptor {
    let mut d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        flags: DESCRIPTOR_FLAG_TELEMETRY,
        run_id,
        period_ns: 1_000_000,
        command_budget_ns: 500_000,
        n_outputs: 2,
        n_inputs: 2,
        n_states: 4,
        watchdog_ticks: 10,
        state_orders: [2, 2, 0, 0, 0, 0, 0, 0],
        plant_name: encode_name("example1").unwrap(),
        ..Default::default()
    };
    d.signal_names[0] = encode_name("y1").unwrap();
    d.signal_names[MAX_OUTPUTS] = encode_name("v1").unwrap();
    d
}

fn output(run_id: u64, seq: u64) -> PlantOutput {
    PlantOutput {
        run_id,
        seq,
        t_plant_s: seq as f64 * 1e-3,
        t_pub_ns: 1_000 + seq,
        deadline_ns: 900 + seq,
        n_outputs: 2,
        flags: OUTPUT_FLAG_LAST,
        y: [0.25, -1.5, 3.0, 4.0, 5.0, 6.0, 7.0, f64::MIN_POSITIVE],
        applied_seq: seq.wrapping_sub(1),
        episode_start: u64::MAX,
        n_inputs: 2,
        applied_kind: 1,
        applied_v: [0.5, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0, f64::MAX],
    }
}

fn command(run_id: u64, seq: u64) -> Command {
    Command {
        run_id,
        seq,
        t_recv_ns: 11,
        t_pub_ns: 12,
        compute_ns: 13,
        n_inputs: 2,
        flags: COMMAND_FLAG_LAST,
        v: [-0.125, 9.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1e300],
    }
}

fn telemetry(run_id: u64, seq: u64) -> Telemetry {
    let mut t = Telemetry {
        run_id,
        seq,
        t_plant_s: 0.5,
        n_states: 4,
        n_inputs: 2,
        flags: 1,
        reserved: 0,
        ..Default::default()
    };
    for (i, x) in t.x.iter_mut().enumerate() {
        *x = i as f64 * 0.5 - 3.0;
    }
    t.v[1] = 2.5;
    t.u[1] = 3.0;
    t
}

/// Polls `f` until it returns `Some`, for at most 5 s.
fn eventually<T>(mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = MonotonicClock.now_ns();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            MonotonicClock.now_ns() - t0 < 5_000_000_000,
            "nothing arrived within 5 s"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

const SECOND: u64 = 1_000_000_000;

#[test]
fn every_sample_type_round_trips_between_two_threads() {
    let world = World::new("roundtrip");
    let run_id = 0x0123_4567_89ab_cdef;
    let (to_plant, from_controller) = mpsc::channel::<&'static str>();
    let (to_controller, from_plant) = mpsc::channel::<&'static str>();

    // A recorder in the test thread, subscribed to the telemetry service the controller never opens.
    let names = ServiceNames::new(&world.opts.loop_name).unwrap();
    // Through the daemons' own path, so that the domain's node counter is 0600 (issue 14).
    let recorder_node = world.opts.create_node("fuzzloop-test-recorder").unwrap();
    let telemetry_svc = fuzzloop_protocol::services::TELEMETRY
        .apply(
            recorder_node
                .service_builder(names.telemetry())
                .publish_subscribe::<Telemetry>(),
        )
        .open_or_create()
        .unwrap();
    let recorder = telemetry_svc.subscriber_builder().create().unwrap();

    let controller_opts = world.opts.clone();
    let controller = std::thread::spawn(move || {
        let mut c = Iceoryx2Controller::open(&controller_opts).unwrap();
        assert_eq!(c.name(), "iceoryx2");
        let clock = MonotonicClock;
        let d = eventually(|| c.receive_descriptor().unwrap());
        assert_eq!(d, descriptor(run_id));
        assert!(c.peer_present().unwrap());
        c.publish_hello(&ControllerHello {
            protocol_version: PROTOCOL_VERSION,
            status: HELLO_ACCEPTED,
            run_id,
            controller_id: 77,
            period_ns: 1_000_000,
            n_outputs: 2,
            n_inputs: 2,
            ..Default::default()
        })
        .unwrap();
        // One sample per wait strategy, each answered with a command.
        for (seq, strategy) in [
            WaitStrategy::Blocking,
            WaitStrategy::Spin,
            WaitStrategy::Predict,
        ]
        .into_iter()
        .enumerate()
        {
            let plan = WaitPlan::new(strategy, Duration::from_micros(50));
            let now = clock.now_ns();
            let r = c.wait_output(&clock, &plan, now, now + 5 * SECOND).unwrap();
            let y = r.value.unwrap_or_else(|| panic!("{strategy}: no sample"));
            assert_eq!(y, output(run_id, seq as u64), "{strategy}");
            assert!(r.at_ns >= now);
            c.publish_command(&command(run_id, seq as u64)).unwrap();
        }
        to_plant.send("commands sent").unwrap();
        assert_eq!(from_plant.recv().unwrap(), "done");
        // The plant has gone: the liveness hook says so.
        eventually(|| (!c.peer_present().unwrap()).then_some(()));
    });

    let mut p = Iceoryx2Plant::open(&world.opts).unwrap();
    let clock = MonotonicClock;
    p.publish_descriptor(&descriptor(run_id)).unwrap();
    let hello = eventually(|| {
        p.refresh().unwrap();
        p.receive_hello().unwrap()
    });
    assert!(hello.accepts(run_id));
    assert_eq!(hello.controller_id, 77);
    eventually(|| p.controller_connected().unwrap().then_some(()));
    assert!(p.peer_present().unwrap());
    for seq in 0..3u64 {
        p.publish_output(&output(run_id, seq)).unwrap();
        let plan = WaitPlan::new(WaitStrategy::Blocking, Duration::from_micros(50));
        let now = clock.now_ns();
        let r = p
            .wait_command(&clock, &plan, now, now + 5 * SECOND)
            .unwrap();
        assert_eq!(r.value, Some(command(run_id, seq)));
        p.publish_telemetry(&telemetry(run_id, seq)).unwrap();
    }
    assert_eq!(from_controller.recv().unwrap(), "commands sent");
    for seq in 0..3u64 {
        let t = *recorder.receive().unwrap().expect("telemetry").payload();
        assert_eq!(t, telemetry(run_id, seq));
    }
    assert!(recorder.receive().unwrap().is_none());
    drop(p);
    to_controller.send("done").unwrap();
    controller.join().unwrap();
    drop(recorder);
    drop(telemetry_svc);
    drop(recorder_node);
    assert_eq!(world.leftovers(), Vec::<String>::new());
}

#[test]
fn a_second_plant_and_a_second_controller_are_refused() {
    let world = World::new("second");
    let _first = Iceoryx2Plant::open(&world.opts).unwrap();
    let opts = world.opts.clone();
    let err = std::thread::spawn(move || Iceoryx2Plant::open(&opts).unwrap_err())
        .join()
        .unwrap();
    match &err {
        TransportError::Busy { what, reason } => {
            assert!(what.contains("another plant"), "{err}");
            // Its first port, on a handshake service (PROTOCOL.md §3: handshake first).
            assert!(reason.contains("descriptor"), "{err}");
        }
        other => panic!("expected Busy, got {other:?}"),
    }
    let _c = Iceoryx2Controller::open(&world.opts).unwrap();
    let opts = world.opts.clone();
    let err = std::thread::spawn(move || Iceoryx2Controller::open(&opts).unwrap_err())
        .join()
        .unwrap();
    assert!(
        matches!(&err, TransportError::Busy { what, .. } if what.contains("another controller")),
        "{err}"
    );
}

#[test]
fn loops_with_different_names_do_not_meet() {
    let world = World::new("apart");
    let mut other = world.opts.clone();
    other.loop_name.push_str("-other");
    let mut p = Iceoryx2Plant::open(&world.opts).unwrap();
    let opts = other.clone();
    let seen = std::thread::spawn(move || {
        let mut c = Iceoryx2Controller::open(&opts).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        (c.receive_descriptor().unwrap(), c.peer_present().unwrap())
    });
    p.publish_descriptor(&descriptor(1)).unwrap();
    assert_eq!(seen.join().unwrap(), (None, false));
    drop(p);
    assert_eq!(world.leftovers(), Vec::<String>::new());
}

#[test]
fn a_bad_loop_name_is_an_error() {
    let mut opts = Iceoryx2Options::new("a/b");
    opts.prefix = Some("fzltr_badname_".into());
    assert!(matches!(
        Iceoryx2Plant::open(&opts),
        Err(TransportError::LoopName(_))
    ));
}
