//! The handshake refuses a plant whose protocol version, dimensions or period differ from the
//! controller's config (PROTOCOL.md section 3), against the real `controller-daemon` over real
//! iceoryx2 shared memory.
//!
//! A fake plant in this test process (the transport's plant end, no loop behind it) publishes a
//! hand-made descriptor. For each mismatch the test checks both sides:
//! - the controller exits 3, prints the one-line message on stderr, writes
//!   `aborted.reason = "protocol_mismatch: <message>"` in `controller.json`, answers no sample
//!   (0 ticks, no row in `controller.csv`) and does not panic;
//! - the fake plant receives a refusing hello for its run id with the right `mismatch` bits, and
//!   the plant-side message rebuilt from that hello (`Mismatch::from_hello`) is the same line.
//!
//! A controller that accepts the descriptor but never connects its plant-output subscriber (it
//! died right after its hello, or does not follow section 3) stops `plant-daemon` within
//! `CONNECT_LIMIT` with one line that says so, exit 1 (issue 14: every set-up step bounded).
//!
//! A test does the same with the Python plant (`plant.py --period 2ms`), whose own message
//! must be the same line too; it is skipped, with a message, when Python lacks `iceoryx2`.
//!
//! **Peers of protocol version 1** (issue 20): a fake v1 plant that, as a v1 plant does, holds
//! `plant-output` with version 1's payload (`fuzzloop/PlantOutput`, 112 bytes) and announces
//! version 1, and a fake v1 controller that holds it too and refuses a v2 plant's descriptor.
//! Both sides get the one version line, not iceoryx2's `IncompatibleTypes`: the daemons open the
//! handshake services first and `plant-output` only after the handshake accepted.

use std::time::{Duration, Instant};

use fuzzloop_protocol::handshake::{
    MISMATCH_INPUTS, MISMATCH_OUTPUTS, MISMATCH_PERIOD, MISMATCH_VERSION, Mismatch,
};
use fuzzloop_protocol::{
    ControllerHello, MAX_OUTPUTS, PROTOCOL_VERSION, PlantDescriptor, encode_name,
};
use fuzzloop_tests::daemon::{AbortReason, controller_summary};
use fuzzloop_tests::external::{CoreLock, Done, World, finish, python, spawn};
use fuzzloop_transport::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport};
use iceoryx2::prelude::ZeroCopySend;

/// Version 1's `PlantOutput` (PROTOCOL.md v1: 112 bytes, type name `fuzzloop/PlantOutput`), as
/// a v1 peer declares it.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("fuzzloop/PlantOutput")]
#[repr(C)]
#[allow(dead_code)] // only its layout matters
struct PlantOutputV1 {
    run_id: u64,
    seq: u64,
    t_plant_s: f64,
    t_pub_ns: u64,
    deadline_ns: u64,
    n_outputs: u32,
    flags: u32,
    y: [f64; MAX_OUTPUTS],
}

/// What a v1 peer holds on `plant-output` in the world of `opts`: the service, created with
/// version 1's payload, and a publisher (`plant`) or a subscriber on it. Dropped in field order.
struct V1Output {
    _port: Box<dyn std::any::Any>,
    _svc: Box<dyn std::any::Any>,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

fn v1_output(opts: &Iceoryx2Options, plant: bool) -> V1Output {
    // Through the daemons' own path, so that the domain's node counter is 0600 (issue 14).
    let node = opts
        .create_node("fuzzloop-test-v1")
        .expect("the v1 peer's node");
    let names = fuzzloop_protocol::ServiceNames::new(&opts.loop_name).unwrap();
    let svc = fuzzloop_protocol::services::PLANT_OUTPUT
        .apply(
            node.service_builder(names.plant_output())
                .publish_subscribe::<PlantOutputV1>(),
        )
        .open_or_create()
        .expect("version 1's plant-output (no v2 peer may have created it before the handshake)");
    let port: Box<dyn std::any::Any> = if plant {
        Box::new(svc.publisher_builder().create().expect("the v1 publisher"))
    } else {
        Box::new(
            svc.subscriber_builder()
                .create()
                .expect("the v1 subscriber"),
        )
    };
    V1Output {
        _port: port,
        _svc: Box::new(svc),
        _node: node,
    }
}

/// A plausible descriptor of an Example-1-like plant without telemetry.
fn descriptor(version: u32, n: u32, period_ns: u64) -> PlantDescriptor {
    let mut d = PlantDescriptor {
        protocol_version: version,
        flags: 0,
        run_id: 0x5eed_0000_0000_0000 | u64::from(std::process::id()),
        period_ns,
        command_budget_ns: period_ns / 2,
        n_outputs: n,
        n_inputs: n,
        n_states: 0,
        watchdog_ticks: 10,
        plant_name: encode_name("fake-plant").unwrap(),
        ..Default::default()
    };
    for i in 0..n as usize {
        d.signal_names[i] = encode_name(&format!("y{}", i + 1)).unwrap();
        d.signal_names[MAX_OUTPUTS + i] = encode_name(&format!("v{}", i + 1)).unwrap();
    }
    d
}

/// Starts `controller-daemon --example 1` in `w`, publishes `d` from a fake plant until a hello
/// for its run id arrives, and returns that hello and the finished controller. A v1 plant
/// (`d.protocol_version == 1`) also holds version 1's `plant-output`, as a real one does.
fn refuse(w: &World, d: &PlantDescriptor) -> (ControllerHello, Done) {
    let out = w.dir.join("out");
    let mut cmd = w.bin("controller-daemon");
    cmd.args([
        "--example",
        "1",
        "--plant-timeout",
        "20s",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(&out);
    let controller = spawn(cmd);
    let opts = Iceoryx2Options {
        prefix: Some(w.prefix.clone()),
        root: Some(w.root_env()),
        ..Iceoryx2Options::new(&w.name)
    };
    let v1 = (d.protocol_version == 1).then(|| v1_output(&opts, true));
    let mut plant = Iceoryx2Plant::open_handshake(&opts).expect("the fake plant opens the loop");
    plant.publish_descriptor(d).unwrap();
    let t0 = Instant::now();
    let mut last_send = Instant::now();
    let hello = loop {
        if let Some(h) = plant.receive_hello().unwrap()
            && h.run_id == d.run_id
        {
            break h;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no hello from the controller within 20 s"
        );
        plant.refresh().unwrap();
        if last_send.elapsed() >= Duration::from_millis(100) {
            plant.publish_descriptor(d).unwrap();
            last_send = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    // Leave, as a refused plant does; the controller then stops.
    drop(plant);
    drop(v1);
    let done = finish(controller, "controller-daemon", Duration::from_secs(20));
    (hello, done)
}

/// Both sides' view of one refusal.
fn check_refusal(test: &str, d: PlantDescriptor, bits: u32, message: &str) {
    let _cores = CoreLock::take();
    let w = World::new(test);
    let (hello, c) = refuse(&w, &d);

    // The plant's side.
    assert!(!hello.accepts(d.run_id), "{test}: the hello must refuse");
    assert_eq!(hello.mismatch, bits, "{test}: mismatch bits");
    let m = Mismatch::from_hello(&hello, &d).expect("a refusal for this run");
    assert_eq!(m.to_string(), message, "{test}: the plant's message");

    // The controller's side.
    assert_eq!(
        c.code(),
        Some(3),
        "{test}: exit code; stderr:\n{}",
        c.stderr
    );
    assert!(
        c.stderr
            .lines()
            .any(|l| l == format!("controller-daemon: {message}")),
        "{test}: the controller prints the message; stderr:\n{}",
        c.stderr
    );
    assert!(!c.stderr.contains("panicked"), "{test}: {}", c.stderr);
    let summary = controller_summary(&w.dir.join("out"));
    assert_eq!(
        summary.aborted.map(|a| a.reason),
        Some(AbortReason::ProtocolMismatch(message.to_string())),
        "{test}"
    );
    assert_eq!(summary.ticks, 0, "{test}: no sample was answered");
    let csv = std::fs::read_to_string(w.dir.join("out/controller.csv")).unwrap_or_default();
    assert!(
        csv.lines().count() <= 1,
        "{test}: controller.csv has rows:\n{csv}"
    );
    assert!(
        w.leftovers().is_empty(),
        "{test}: files left behind: {:?}",
        w.leftovers()
    );
}

#[test]
fn a_wrong_protocol_version_is_refused_alone() {
    // Another version: its other fields mean nothing, so only the version is reported, even
    // though the dimensions differ too.
    check_refusal(
        "version",
        descriptor(PROTOCOL_VERSION + 1, 1, 1_000_000),
        MISMATCH_VERSION,
        &format!(
            "protocol mismatch, the loop does not start: protocol version: plant {}, controller {PROTOCOL_VERSION} (the controller speaks protocol v{PROTOCOL_VERSION}; update it to v{}: see PROTOCOL.md)",
            PROTOCOL_VERSION + 1,
            PROTOCOL_VERSION + 1
        ),
    );
}

#[test]
fn a_v1_plant_gets_one_version_line_on_both_sides() {
    // It holds plant-output with version 1's payload: the controller never opens that service
    // before the handshake, so it reads the version instead of meeting IncompatibleTypes.
    check_refusal(
        "v1plant",
        descriptor(1, 2, 1_000_000),
        MISMATCH_VERSION,
        "protocol mismatch, the loop does not start: protocol version: plant 1, controller 2 (the plant speaks protocol v1; update it to v2: see PROTOCOL.md)",
    );
}

#[test]
fn a_v1_controller_gets_one_version_line_from_the_plant() {
    use fuzzloop_protocol::handshake::{Expected, check_descriptor, hello};
    let _cores = CoreLock::take();
    let w = World::new("v1ctl");
    let opts = Iceoryx2Options {
        prefix: Some(w.prefix.clone()),
        root: Some(w.root_env()),
        ..Iceoryx2Options::new(&w.name)
    };
    // A v1 controller started first: it created plant-output with version 1's payload.
    let v1 = v1_output(&opts, false);
    let mut ctl = Iceoryx2Controller::open_handshake(&opts).expect("the fake v1 controller");
    let mut plant = w.bin("plant-daemon");
    plant
        .args(["--example", "1", "--duration", "2s", "--loop-name", &w.name])
        .arg("--out")
        .arg(w.dir.join("plant"));
    let plant = spawn(plant);
    let t0 = Instant::now();
    let d = loop {
        if let Some(d) = ctl.receive_descriptor().unwrap() {
            break d;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no descriptor within 20 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(d.protocol_version, PROTOCOL_VERSION);
    // The descriptor's layout is version-independent: a v1 controller reads it, and refuses.
    let v1_expects = Expected {
        protocol_version: 1,
        ..Expected::new(2, 2, 1_000_000)
    };
    let result = check_descriptor(&d, &v1_expects);
    ctl.publish_hello(&hello(&d, &v1_expects, 0x1, &result))
        .unwrap();
    let p = finish(plant, "plant-daemon", Duration::from_secs(30));
    drop(ctl);
    drop(v1);
    let message = "protocol mismatch, the loop does not start: protocol version: plant 2, controller 1 (the controller speaks protocol v1; update it to v2: see PROTOCOL.md)";
    assert_eq!(p.code(), Some(3), "plant-daemon stderr:\n{}", p.stderr);
    assert!(
        p.stderr
            .lines()
            .any(|l| l == format!("plant-daemon: {message}")),
        "plant-daemon stderr:\n{}",
        p.stderr
    );
    assert!(!p.stderr.contains("IncompatibleTypes"), "{}", p.stderr);
    assert!(!p.stderr.contains("panicked"), "{}", p.stderr);
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

#[test]
fn wrong_dimensions_are_refused() {
    check_refusal(
        "dims",
        descriptor(PROTOCOL_VERSION, 1, 1_000_000),
        MISMATCH_OUTPUTS | MISMATCH_INPUTS,
        "protocol mismatch, the loop does not start: outputs: plant 1, controller 2; inputs: plant 1, controller 2",
    );
}

#[test]
fn a_wrong_period_is_refused() {
    check_refusal(
        "period",
        descriptor(PROTOCOL_VERSION, 2, 2_000_000),
        MISMATCH_PERIOD,
        "protocol mismatch, the loop does not start: period: plant 2000000 ns, controller 1000000 ns",
    );
}

#[test]
fn the_python_plant_is_refused_with_the_same_message_on_both_sides() {
    let Some(py) = python() else { return };
    let _cores = CoreLock::take();
    let w = World::new("pyperiod");
    let message = "protocol mismatch, the loop does not start: period: plant 2000000 ns, controller 1000000 ns";
    let mut cmd = w.bin("controller-daemon");
    cmd.args([
        "--example",
        "1",
        "--plant-timeout",
        "20s",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(w.dir.join("out"));
    let controller = spawn(cmd);
    let plant = spawn(w.python_plant(
        &py,
        &[
            "--period",
            "2ms",
            "--duration",
            "1s",
            "--controller-timeout",
            "20s",
        ],
    ));
    let p = finish(plant, "plant.py", Duration::from_secs(30));
    let c = finish(controller, "controller-daemon", Duration::from_secs(30));
    assert_eq!(p.code(), Some(3), "plant.py stderr:\n{}", p.stderr);
    assert!(
        p.stderr
            .lines()
            .any(|l| l == format!("plant.py: {message}")),
        "plant.py stderr:\n{}",
        p.stderr
    );
    assert!(!p.stderr.contains("Traceback"), "{}", p.stderr);
    assert_eq!(c.code(), Some(3), "controller stderr:\n{}", c.stderr);
    assert!(
        c.stderr
            .lines()
            .any(|l| l == format!("controller-daemon: {message}")),
        "controller stderr:\n{}",
        c.stderr
    );
    assert_eq!(controller_summary(&w.dir.join("out")).ticks, 0);
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

/// A service of the loop's name that carries another payload type (a squatter, or a peer built
/// from another protocol): the daemon that meets it says what differs, read from the existing
/// service's static config, not only `IncompatibleTypes`.
#[test]
fn a_service_of_another_payload_type_is_refused_naming_what_differs() {
    let w = World::new("hstypes");
    let opts = Iceoryx2Options {
        prefix: Some(w.prefix.clone()),
        root: Some(w.root_env()),
        ..Iceoryx2Options::new(&w.name)
    };
    // Through the daemons' own path, so that the domain's node counter is 0600 (issue 14).
    let node = opts
        .create_node("fuzzloop-test-squatter")
        .expect("a node of the test");
    let names = fuzzloop_protocol::ServiceNames::new(&w.name).unwrap();
    // The controller's side opens the hello service first: squat it with 16 bytes of u64.
    let _squat = node
        .service_builder(names.hello())
        .publish_subscribe::<[u64; 2]>()
        .open_or_create()
        .expect("the squatting service");
    let mut c = w.bin("controller-daemon");
    c.args([
        "--example",
        "1",
        "--plant-timeout",
        "2s",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(w.dir.join("out"));
    let d = finish(spawn(c), "controller-daemon", Duration::from_secs(60));
    assert_eq!(d.code(), Some(1), "{}", d.stderr);
    assert!(
        d.stderr.contains("the existing service carries `") && d.stderr.contains("bytes"),
        "names the type and the sizes: {}",
        d.stderr
    );
}

/// A controller started first, whose plant cannot open the loop (its payload types differ) or
/// opens it and never announces itself: the `plant_timeout` reason says what the controller can
/// see of the other end, not only that nothing came.
#[test]
fn a_controller_started_first_says_what_it_saw_of_a_plant_that_never_announced_itself() {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
    let _cores = CoreLock::take();
    for holds_output in [false, true] {
        let w = World::new(if holds_output { "hsquiet" } else { "hsfirst" });
        let opts = Iceoryx2Options {
            prefix: Some(w.prefix.clone()),
            root: Some(w.root_env()),
            ..Iceoryx2Options::new(&w.name)
        };
        let out = w.dir.join("out");
        let mut c = w.bin("controller-daemon");
        c.args([
            "--example",
            "1",
            "--plant-timeout",
            "3s",
            "--loop-name",
            &w.name,
        ])
        .arg("--out")
        .arg(&out);
        let controller = spawn(c);
        let node = opts
            .create_node("fuzzloop-test-plant")
            .expect("a node of the test");
        let names = fuzzloop_protocol::ServiceNames::new(&w.name).unwrap();
        // A plant of other payload types: iceoryx2 refuses it once the controller has created
        // the loop's services (the handshake's first: plant-output waits for an accepted plant).
        let t0 = Instant::now();
        loop {
            match node
                .service_builder(names.descriptor())
                .publish_subscribe::<[u64; 2]>()
                .open()
            {
                Err(PublishSubscribeOpenError::IncompatibleTypes) => break,
                Err(_) => {}
                Ok(_) => panic!("a service of another type must be refused"),
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the controller created no descriptor service"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        // A plant that opens the loop and then says nothing.
        let quiet = holds_output.then(|| Iceoryx2Plant::open(&opts).expect("the quiet plant"));
        let d = finish(controller, "controller-daemon", Duration::from_secs(30));
        drop(quiet);
        assert_eq!(d.code(), Some(3), "{}", d.stderr);
        let cj = controller_summary(&out);
        let reason = cj.aborted.as_ref().map(|a| a.reason.clone());
        let Some(AbortReason::PlantTimeout(detail)) = reason else {
            panic!("plant_timeout expected: {reason:?}\n{}", d.stderr);
        };
        if holds_output {
            assert!(detail.contains("a plant holds `"), "{detail}");
            assert!(detail.contains("alive (pid "), "{detail}");
        } else {
            assert!(
                detail.contains("no plant opened this loop's services")
                    && detail.contains("payload types"),
                "{detail}"
            );
        }
    }
}

#[test]
fn a_controller_that_accepts_but_never_subscribes_stops_the_plant_in_bounded_time() {
    use fuzzloop_protocol::handshake::Expected;
    use fuzzloop_protocol::services;
    use fuzzloop_transport::iox::pubsub;
    let _cores = CoreLock::take();
    let w = World::new("hsnosub");
    let opts = Iceoryx2Options {
        prefix: Some(w.prefix.clone()),
        root: Some(w.root_env()),
        ..Iceoryx2Options::new(&w.name)
    };
    let mut p = w.bin("plant-daemon");
    p.args(["--example", "1", "--duration", "1s", "--loop-name", &w.name])
        .arg("--out")
        .arg(w.dir.join("plant"));
    let plant = spawn(p);
    // A controller of hello and descriptor only: no plant-output subscriber.
    let node = opts
        .create_node("fuzzloop-test-controller")
        .expect("a node of the test");
    let names = fuzzloop_protocol::ServiceNames::new(&w.name).unwrap();
    let desc = pubsub::<PlantDescriptor>(&node, names.descriptor(), &services::DESCRIPTOR)
        .expect("the descriptor service");
    let hello = pubsub::<ControllerHello>(&node, names.hello(), &services::HELLO)
        .expect("the hello service");
    let desc_sub = desc.subscriber_builder().create().unwrap();
    let hello_pub = hello.publisher_builder().create().unwrap();
    let t0 = Instant::now();
    let d = loop {
        if let Some(s) = desc_sub.receive().unwrap() {
            break *s.payload();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no descriptor from plant-daemon"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    let expected = Expected {
        protocol_version: d.protocol_version,
        n_outputs: d.n_outputs,
        n_inputs: d.n_inputs,
        period_ns: d.period_ns,
    };
    let controller_id = 0x0e14_0000_0000_0001;
    hello_pub
        .send_copy(fuzzloop_protocol::handshake::hello(
            &d,
            &expected,
            controller_id,
            &Ok(()),
        ))
        .unwrap();
    let sent = Instant::now();
    let done = finish(plant, "plant-daemon", Duration::from_secs(30));
    let waited = sent.elapsed();
    drop((hello_pub, desc_sub, hello, desc, node));
    assert_eq!(done.code(), Some(1), "{}", done.stderr);
    let line = format!(
        "controller {controller_id:#018x} accepted the descriptor, but no subscriber of its \
         plant-output connected within {}",
        fuzzloop_rt::duration::format_duration(fuzzloop_node::handshake::CONNECT_LIMIT)
    );
    assert!(done.stderr.contains(&line), "{line:?} in\n{}", done.stderr);
    // Bounded: the limit, plus a process's start and exit.
    assert!(
        waited >= fuzzloop_node::handshake::CONNECT_LIMIT
            && waited < fuzzloop_node::handshake::CONNECT_LIMIT + Duration::from_secs(10),
        "stopped after {waited:?}"
    );
}
