//! The UDP and Unix-datagram transports between two threads (a plant and a controller, each with
//! its own sockets): every sample type makes the trip with every field intact, the three wait
//! strategies receive, a second plant or controller on a loop is refused, a killed plant's stale
//! files are replaced, and no file is left behind.
//!
//! Every test has its own loop name and its own root directory (and so, for UDP, its own ports),
//! so the tests run in parallel with each other and with a loop a user has running.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use fuzzloop_protocol::controller_to_plant::{COMMAND_FLAG_LAST, HELLO_ACCEPTED};
use fuzzloop_protocol::plant_to_controller::{DESCRIPTOR_FLAG_TELEMETRY, OUTPUT_FLAG_LAST};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_OUTPUTS, PROTOCOL_VERSION, PlantDescriptor, PlantOutput,
    Telemetry, encode_name,
};
use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_transport::socket::{SocketController, SocketPlant, TelemetryReceiver};
use fuzzloop_transport::udp::UdpOptions;
use fuzzloop_transport::uds::UdsOptions;
use fuzzloop_transport::{ControllerTransport, PlantTransport, TransportError, WaitPlan};

/// Which socket transport, with the test's own loop name and root directory.
#[derive(Clone)]
enum Kind {
    Udp(UdpOptions),
    Uds(UdsOptions),
}

impl Kind {
    fn plant(&self) -> Result<SocketPlant, TransportError> {
        match self {
            Kind::Udp(o) => o.plant(),
            Kind::Uds(o) => o.plant(),
        }
    }
    fn controller(&self) -> Result<SocketController, TransportError> {
        match self {
            Kind::Udp(o) => o.controller(),
            Kind::Uds(o) => o.controller(),
        }
    }
    fn recorder(&self) -> Result<TelemetryReceiver, TransportError> {
        match self {
            Kind::Udp(o) => o.telemetry_receiver(),
            Kind::Uds(o) => o.telemetry_receiver(),
        }
    }
    fn name(&self) -> &'static str {
        match self {
            Kind::Udp(_) => "udp",
            Kind::Uds(_) => "uds",
        }
    }
    fn loop_dir(&self) -> PathBuf {
        match self {
            Kind::Udp(o) => o
                .dir
                .clone()
                .unwrap()
                .join(format!("fuzzloop-{}.udp", o.loop_name)),
            Kind::Uds(o) => o.loop_dir().unwrap(),
        }
    }
}

/// A test's own root directory, removed at the end.
struct World {
    root: PathBuf,
}

impl World {
    fn new(test: &str) -> Self {
        let root = std::env::temp_dir().join(format!("fzlst-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        World { root }
    }

    fn kinds(&self, test: &str) -> [Kind; 2] {
        let loop_name = format!("st-{}-{test}", std::process::id());
        let mut udp = UdpOptions::new(&loop_name);
        udp.dir = Some(self.root.clone());
        let mut uds = UdsOptions::new(&loop_name);
        uds.dir = Some(self.root.clone());
        [Kind::Udp(udp), Kind::Uds(uds)]
    }

    /// Everything left under the root (files and directories).
    fn leftovers(&self) -> Vec<String> {
        fn walk(p: &Path, left: &mut Vec<String>) {
            if let Ok(dir) = std::fs::read_dir(p) {
                for e in dir.flatten() {
                    left.push(e.path().display().to_string());
                    if e.path().is_dir() {
                        walk(&e.path(), left);
                    }
                }
            }
        }
        let mut left = Vec::new();
        walk(&self.root, &mut left);
        left
    }
}

impl Drop for World {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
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
    d.reserved[5] = 0xdead_beef;
    d
}

fn hello(run_id: u64) -> ControllerHello {
    ControllerHello {
        protocol_version: PROTOCOL_VERSION,
        status: HELLO_ACCEPTED,
        run_id,
        controller_id: 77,
        period_ns: 1_000_000,
        n_outputs: 2,
        n_inputs: 2,
        ..Default::default()
    }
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
    t.u[1] = f64::NEG_INFINITY;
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

/// The handshake, one y and one v per wait strategy, telemetry to a recorder, the liveness hook,
/// and a clean stop, over `kind`.
fn round_trip(kind: Kind) {
    let run_id = 0x0123_4567_89ab_cdef;
    let (to_plant, from_controller) = mpsc::channel::<&'static str>();
    let (to_controller, from_plant) = mpsc::channel::<&'static str>();
    let mut recorder = kind.recorder().unwrap();

    let controller_kind = kind.clone();
    let controller = std::thread::spawn(move || {
        let mut c = controller_kind.controller().unwrap();
        assert_eq!(c.name(), controller_kind.name());
        let clock = MonotonicClock;
        // The plant re-sends its descriptor; the newest one is returned.
        let d = eventually(|| c.receive_descriptor().unwrap());
        assert_eq!(d, descriptor(run_id));
        assert!(c.peer_present().unwrap());
        c.publish_hello(&hello(run_id)).unwrap();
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
        assert_eq!(c.foreign_frames(), 0);
        to_plant.send("commands sent").unwrap();
        assert_eq!(from_plant.recv().unwrap(), "done");
        eventually(|| (!c.peer_present().unwrap()).then_some(()));
    });

    let mut p = kind.plant().unwrap();
    assert_eq!(p.name(), kind.name());
    let clock = MonotonicClock;
    // Published before the controller may be there: dropped, and re-sent below (the resend rule).
    p.publish_descriptor(&descriptor(run_id)).unwrap();
    let mut last_resend = clock.now_ns();
    let h = eventually(|| {
        p.refresh().unwrap();
        if clock.now_ns() - last_resend > 20_000_000 {
            p.publish_descriptor(&descriptor(run_id)).unwrap();
            last_resend = clock.now_ns();
        }
        p.receive_hello().unwrap()
    });
    assert_eq!(h, hello(run_id));
    assert!(p.controller_connected().unwrap());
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
        let t = eventually(|| recorder.receive().unwrap());
        assert_eq!(t.seq, seq);
        // NaN-free but with an infinity: compare bit for bit through PartialEq.
        assert_eq!(t, telemetry(run_id, seq));
    }
    assert!(recorder.receive().unwrap().is_none());
    assert_eq!(p.foreign_frames(), 0);
    drop(p);
    to_controller.send("done").unwrap();
    controller.join().unwrap();
    drop(recorder);
    assert!(
        !kind.loop_dir().exists(),
        "{} left behind",
        kind.loop_dir().display()
    );
}

#[test]
fn every_sample_type_round_trips_over_udp_and_uds() {
    let world = World::new("roundtrip");
    for kind in world.kinds("roundtrip") {
        round_trip(kind);
    }
    assert_eq!(world.leftovers(), Vec::<String>::new());
}

#[test]
fn a_second_plant_and_a_second_controller_are_refused() {
    let world = World::new("second");
    for kind in world.kinds("second") {
        let _p = kind.plant().unwrap();
        let err = kind.plant().unwrap_err();
        assert!(
            matches!(&err, TransportError::Busy { what, .. } if what.contains("another plant")),
            "{}: {err}",
            kind.name()
        );
        let _c = kind.controller().unwrap();
        let err = kind.controller().unwrap_err();
        assert!(
            matches!(&err, TransportError::Busy { what, .. } if what.contains("another controller")),
            "{}: {err}",
            kind.name()
        );
    }
    assert_eq!(world.leftovers(), Vec::<String>::new());
}

#[test]
fn a_killed_plants_stale_files_are_replaced() {
    let world = World::new("stale");
    for kind in world.kinds("stale") {
        // A pid that cannot be alive (above pid_max) and, for uds, a socket file nobody holds.
        let dir = kind.loop_dir();
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("plant.pid"), "2147483647\n").unwrap();
        if let Kind::Uds(_) = kind {
            std::fs::write(dir.join("command.sock"), "").unwrap();
        }
        let mut p = kind.plant().unwrap();
        let mut c = kind.controller().unwrap();
        p.publish_output(&output(5, 0)).unwrap();
        let y = eventually(|| c.receive_output().unwrap());
        assert_eq!(y, output(5, 0));
        c.publish_command(&command(5, 0)).unwrap();
        assert_eq!(eventually(|| p.receive_command().unwrap()), command(5, 0));
        drop(c);
        drop(p);
        assert!(!dir.exists(), "{}", kind.name());
    }
    assert_eq!(world.leftovers(), Vec::<String>::new());
}

#[test]
fn a_restarted_controller_is_reached_again() {
    let world = World::new("restart");
    for kind in world.kinds("restart") {
        let mut p = kind.plant().unwrap();
        for round in 0..2u64 {
            let mut c = kind.controller().unwrap();
            // The first send after a restart may find the old peer gone: the plant keeps sending.
            let y = eventually(|| {
                p.publish_output(&output(1, round)).unwrap();
                c.receive_output().unwrap()
            });
            assert_eq!(y.seq, round, "{}", kind.name());
            let v = eventually(|| {
                c.publish_command(&command(1, round)).unwrap();
                p.receive_command().unwrap()
            });
            assert_eq!(v.seq, round, "{}", kind.name());
            drop(c);
            eventually(|| (!p.peer_present().unwrap()).then_some(()));
        }
    }
}

#[test]
fn sends_to_an_absent_peer_are_dropped_and_blocking_times_out() {
    let world = World::new("absent");
    for kind in world.kinds("absent") {
        let mut p = kind.plant().unwrap();
        for seq in 0..5 {
            p.publish_output(&output(1, seq)).unwrap();
            p.publish_telemetry(&telemetry(1, seq)).unwrap();
        }
        if let Kind::Uds(_) = kind {
            // A Unix send knows the peer's file is missing; UDP learns it only from an ICMP
            // error after the fact (and the send after it goes out), so it cannot count drops.
            assert_eq!(p.dropped_outputs(), 5);
        }
        assert!(!p.peer_present().unwrap());
        let clock = MonotonicClock;
        let plan = WaitPlan::new(WaitStrategy::Blocking, Duration::ZERO);
        let now = clock.now_ns();
        let r = p.wait_command(&clock, &plan, now, now + 2_000_000).unwrap();
        assert_eq!(r.value, None);
        assert!(r.at_ns >= now + 2_000_000);
    }
}

#[test]
fn a_bad_loop_name_is_an_error() {
    assert!(matches!(
        UdsOptions::new("a/b").plant(),
        Err(TransportError::LoopName(_))
    ));
    assert!(matches!(
        UdpOptions::new("a b").controller(),
        Err(TransportError::LoopName(_))
    ));
}
