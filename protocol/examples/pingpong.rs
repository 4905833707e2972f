//! A two-process check of the iceoryx2 0.10 calls the daemons use, on the real fuzzloop services.
//! It measures nothing; it proves that the calls work between two processes and leave no files
//! behind. `docs/iceoryx2-notes.md` is written from it.
//!
//! Terminal 1 (the plant: owns the clock, publishes the descriptor, then `--ticks` samples):
//!     cargo run -p fuzzloop-protocol --example pingpong -- plant --loop demo --ticks 1000
//! Terminal 2 (the controller: accepts the descriptor, answers every sample):
//!     cargo run -p fuzzloop-protocol --example pingpong -- controller --loop demo
//!
//! Other roles, for the fail-safe experiments:
//!     ... -- hold --loop demo          a plant that opens its ports and sleeps (kill -9 it)
//!     ... -- second-plant --loop demo  tries to be a second plant on the loop: prints the refusal
//!     ... -- nodes [--cleanup]         lists nodes (alive/dead); --cleanup removes dead ones' files
//!
//! Every role runs in this OS user's iceoryx2 domain (`fuzzloop_u<uid>_`, `/tmp/fuzzloop-<uid>/`,
//! PROTOCOL.md section 2) and takes `--prefix P` and `--root DIR` to isolate it (iceoryx2's
//! `global.prefix` and `global.root-path`), and `--wait spin|blocking` (controller and plant, default blocking).

use std::cell::Cell;
use std::hash::{BuildHasher, Hasher};
use std::process::ExitCode;
use std::time::Duration;

use fuzzloop_protocol::controller_to_plant::COMMAND_FLAG_LAST;
use fuzzloop_protocol::handshake::{self, Expected, Mismatch};
use fuzzloop_protocol::plant_to_controller::{APPLIED_NONE, NO_SEQ, NO_TICK, OUTPUT_FLAG_LAST};
use fuzzloop_protocol::services::{self, EVENT_SAMPLE_PUBLISHED};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_INPUTS, MAX_OUTPUTS, PROTOCOL_VERSION, PlantDescriptor,
    PlantOutput, ServiceNames, encode_name,
};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

const PERIOD_NS: u64 = 1_000_000;

/// Command-line options shared by all roles.
struct Opts {
    role: String,
    loop_name: String,
    ticks: u64,
    prefix: Option<String>,
    root: Option<String>,
    blocking: bool,
    cleanup: bool,
}

fn parse() -> Result<Opts, String> {
    let mut args = std::env::args().skip(1);
    let role = args.next().ok_or("usage: pingpong ROLE [--loop L] ...")?;
    let mut o = Opts {
        role,
        loop_name: "demo".into(),
        ticks: 1000,
        prefix: None,
        root: None,
        blocking: true,
        cleanup: false,
    };
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--loop" => o.loop_name = val()?,
            "--ticks" => o.ticks = val()?.parse().map_err(|e| format!("--ticks: {e}"))?,
            "--prefix" => o.prefix = Some(val()?),
            "--root" => o.root = Some(val()?),
            "--wait" => o.blocking = val()? == "blocking",
            "--cleanup" => o.cleanup = true,
            _ => return Err(format!("unknown argument {a}")),
        }
    }
    Ok(o)
}

/// The iceoryx2 config: defaults, in this OS user's own domain (`fuzzloop_u<uid>_`,
/// `/tmp/fuzzloop-<uid>/`, PROTOCOL.md section 2) unless `--prefix` / `--root` say otherwise.
/// `Config::default()` (not `Config::global_config()`) never reads a config file.
fn config(o: &Opts) -> Result<Config, Box<dyn core::error::Error>> {
    let mut config = Config::default();
    let (prefix, root) = domain(o);
    config.global.prefix = FileName::new(prefix.as_bytes())?;
    config.global.set_root_path(&Path::new(root.as_bytes())?);
    Ok(config)
}

/// The prefix and root in force.
fn domain(o: &Opts) -> (String, String) {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    let prefix = o
        .prefix
        .clone()
        .unwrap_or_else(|| services::default_iox_prefix(uid));
    let mut root = o
        .root
        .clone()
        .unwrap_or_else(|| services::default_iox_root(uid));
    if !root.ends_with('/') {
        root.push('/');
    }
    (prefix, root)
}

fn node(o: &Opts, name: &str) -> Result<Node<ipc::Service>, Box<dyn core::error::Error>> {
    let node = NodeBuilder::new()
        .name(&NodeName::new(name)?)
        .config(&config(o)?)
        // fuzzloop's rt crate owns SIGINT/SIGTERM; iceoryx2 must not install handlers.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    // iceoryx2 creates the domain's node counter 0666: make ours 0600 (PROTOCOL.md section 2;
    // the daemons also refuse a domain whose files another user owns).
    let (prefix, _) = domain(o);
    for e in std::fs::read_dir("/dev/shm")?.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.starts_with(&prefix) && n.ends_with(".global_mgmt") {
            use std::os::unix::fs::{MetadataExt, PermissionsExt};
            let m = std::fs::symlink_metadata(e.path())?;
            // SAFETY: geteuid has no preconditions.
            if m.is_file() && m.uid() == unsafe { libc::geteuid() } && m.mode() & 0o077 != 0 {
                std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600))?;
            }
        }
    }
    Ok(node)
}

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn random_u64() -> u64 {
    let mut h = std::hash::RandomState::new().build_hasher();
    h.write_u64(now_ns());
    h.write_u32(std::process::id());
    h.finish()
}

fn descriptor(run_id: u64) -> Result<PlantDescriptor, Box<dyn core::error::Error>> {
    let mut d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        run_id,
        period_ns: PERIOD_NS,
        command_budget_ns: PERIOD_NS / 2,
        n_outputs: 1,
        n_inputs: 1,
        watchdog_ticks: 10,
        plant_name: encode_name("pingpong")?,
        ..Default::default()
    };
    d.signal_names[0] = encode_name("y1")?;
    d.signal_names[MAX_OUTPUTS] = encode_name("v1")?;
    Ok(d)
}

/// The plant's sample of tick `k` of `ticks` (deadline `deadline_ns`): y_1 = k.
fn output(run_id: u64, k: u64, ticks: u64, deadline_ns: u64) -> PlantOutput {
    PlantOutput {
        run_id,
        seq: k,
        t_plant_s: k as f64 * PERIOD_NS as f64 * 1e-9,
        t_pub_ns: now_ns().max(deadline_ns),
        deadline_ns,
        n_outputs: 1,
        flags: if k + 1 == ticks { OUTPUT_FLAG_LAST } else { 0 },
        y: [k as f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        // This plant integrates nothing: it applies no command (v = 0, kind none) over a
        // run that is one episode from tick 0 (PROTOCOL.md §7).
        applied_seq: NO_SEQ,
        episode_start: if k == 0 { NO_TICK } else { 0 },
        n_inputs: 1,
        applied_kind: APPLIED_NONE,
        applied_v: [0.0; MAX_INPUTS],
    }
}

/// Dead or only slow? Asks iceoryx2 about the nodes on the command service (off the hot path),
/// and removes the resources of dead ones.
fn report_peers(
    cmd_svc: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        Command,
        (),
    >,
) -> Result<(), Box<dyn core::error::Error>> {
    cmd_svc.nodes(|state| {
        match state {
            NodeState::Alive(v) => {
                println!("plant:   peer alive {}", v.id().value())
            }
            NodeState::Dead(v) => println!("plant:   peer dead {}", v.id().value()),
            NodeState::Inaccessible(id) => {
                println!("plant:   peer inaccessible {}", id.value())
            }
            NodeState::Undefined(id) => {
                println!("plant:   peer undefined {}", id.value())
            }
        }
        CallbackProgression::Continue
    })?;
    let c = cmd_svc.try_cleanup_dead_nodes();
    println!(
        "plant:   cleanup: {} removed, {} failed",
        c.cleanups, c.failed_cleanups
    );
    Ok(())
}

fn plant(o: &Opts) -> Result<(), Box<dyn core::error::Error>> {
    let names = ServiceNames::new(&o.loop_name)?;
    let node = node(o, "pingpong-plant")?;

    // Handshake services first: they never change layout, so a version mismatch is reportable.
    let desc_svc = services::DESCRIPTOR
        .apply(
            node.service_builder(names.descriptor())
                .publish_subscribe::<PlantDescriptor>(),
        )
        .open_or_create()?;
    let hello_svc = services::HELLO
        .apply(
            node.service_builder(names.hello())
                .publish_subscribe::<ControllerHello>(),
        )
        .open_or_create()?;
    let desc_pub = desc_svc.publisher_builder().create()?;
    let hello_sub = hello_svc.subscriber_builder().create()?;

    let run_id = random_u64();
    let d = descriptor(run_id)?;
    desc_pub.loan_uninit()?.write_payload(d).send()?;
    println!("plant: run {run_id:#018x}: descriptor published, waiting for a controller");

    // Wait for an accepted hello. History (size 1) reaches a late subscriber only when the
    // publisher updates its connections, so keep doing that (a send does it too).
    let mut last_resend = now_ns();
    loop {
        if let Some(h) = hello_sub.receive()? {
            let h: ControllerHello = *h.payload();
            if h.accepts(run_id) {
                println!("plant: accepted by controller {:#018x}", h.controller_id);
                break;
            }
            if let Some(m) = Mismatch::from_hello(&h, &d) {
                return Err(m.to_string().into());
            }
        }
        desc_pub.update_connections()?;
        if now_ns() - last_resend > services::DESCRIPTOR_RESEND_PERIOD_MS * 1_000_000 {
            desc_pub.loan_uninit()?.write_payload(d).send()?;
            last_resend = now_ns();
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let out_svc = services::PLANT_OUTPUT
        .apply(
            node.service_builder(names.plant_output())
                .publish_subscribe::<PlantOutput>(),
        )
        .open_or_create()?;
    let cmd_svc = services::COMMAND
        .apply(
            node.service_builder(names.command())
                .publish_subscribe::<Command>(),
        )
        .open_or_create()?;
    let out_pub = out_svc.publisher_builder().create()?;
    let cmd_sub = cmd_svc.subscriber_builder().create()?;
    let out_event = services::PLANT_OUTPUT_EVENT
        .apply(node.service_builder(names.plant_output_event()).event())
        .open_or_create()?;
    let cmd_event = services::COMMAND_EVENT
        .apply(node.service_builder(names.command_event()).event())
        .open_or_create()?;
    let notifier = out_event
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_PUBLISHED))
        .create()?;
    let listener = cmd_event.listener_builder().create()?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let guard = waitset.attach_notification(&listener)?;

    // The controller's command subscriber may connect a little after the hello; a sample sent
    // before a subscriber is connected is not delivered (history 0). Wait until one is there.
    while out_svc.dynamic_config().number_of_subscribers() == 0 {
        std::thread::sleep(Duration::from_millis(1));
    }

    let start = now_ns();
    let mut answered = 0u64;
    for k in 0..o.ticks {
        let deadline_ns = start + k * PERIOD_NS;
        let sample = out_pub.loan_uninit()?;
        let y = output(run_id, k, o.ticks, deadline_ns);
        sample.write_payload(y).send()?;
        notifier.notify()?;

        // Wait for the answer to k (lockstep-like: no deadline in this example).
        'answer: loop {
            if o.blocking {
                let woke = Cell::new(false);
                waitset.wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&guard) {
                            woke.set(true);
                            // Consume the notification, or the WaitSet wakes at once again.
                            let _ = listener.try_wait(|_| {});
                        }
                        CallbackProgression::Continue
                    },
                    Duration::from_secs(1),
                )?;
                if !woke.get() {
                    // No answer for 1 s: the controller may have died and a new one started.
                    // It only sees the descriptor (history) once we update connections, and
                    // only sees y_k if we send it again (history 0).
                    println!("plant: no answer to tick {k} for 1 s, re-publishing");
                    report_peers(&cmd_svc)?;
                    desc_pub.update_connections()?;
                    out_pub.send_copy(y)?;
                    notifier.notify()?;
                }
            }
            while let Some(c) = cmd_sub.receive()? {
                let c: Command = *c.payload();
                c.check()?;
                if c.run_id == run_id && c.seq == k && c.v[0] == -(k as f64) {
                    answered += 1;
                    break 'answer;
                }
            }
        }
    }
    println!("plant: {answered} of {} ticks answered", o.ticks);
    Ok(())
}

fn controller(o: &Opts) -> Result<(), Box<dyn core::error::Error>> {
    let names = ServiceNames::new(&o.loop_name)?;
    let node = node(o, "pingpong-controller")?;
    let controller_id = random_u64();
    let expected = Expected::new(1, 1, PERIOD_NS);

    let desc_svc = services::DESCRIPTOR
        .apply(
            node.service_builder(names.descriptor())
                .publish_subscribe::<PlantDescriptor>(),
        )
        .open_or_create()?;
    let hello_svc = services::HELLO
        .apply(
            node.service_builder(names.hello())
                .publish_subscribe::<ControllerHello>(),
        )
        .open_or_create()?;
    // Publisher first: a second controller on this loop fails here (max_publishers = 1).
    let hello_pub = hello_svc.publisher_builder().create()?;
    let desc_sub = desc_svc.subscriber_builder().create()?;

    let d = loop {
        if let Some(s) = desc_sub.receive()? {
            break *s.payload();
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let result = handshake::check_descriptor(&d, &expected);
    // Create the data ports before accepting, so that the plant's first sample finds them.
    let out_svc = services::PLANT_OUTPUT
        .apply(
            node.service_builder(names.plant_output())
                .publish_subscribe::<PlantOutput>(),
        )
        .open_or_create()?;
    let cmd_svc = services::COMMAND
        .apply(
            node.service_builder(names.command())
                .publish_subscribe::<Command>(),
        )
        .open_or_create()?;
    let cmd_pub = cmd_svc.publisher_builder().create()?;
    let out_sub = out_svc.subscriber_builder().create()?;
    let out_event = services::PLANT_OUTPUT_EVENT
        .apply(node.service_builder(names.plant_output_event()).event())
        .open_or_create()?;
    let cmd_event = services::COMMAND_EVENT
        .apply(node.service_builder(names.command_event()).event())
        .open_or_create()?;
    let listener = out_event.listener_builder().create()?;
    let notifier = cmd_event
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_PUBLISHED))
        .create()?;

    hello_pub
        .loan_uninit()?
        .write_payload(handshake::hello(&d, &expected, controller_id, &result))
        .send()?;
    if let Err(m) = result {
        return Err(m.to_string().into());
    }
    println!(
        "controller: accepted plant {:?}, run {:#018x}",
        d.name().unwrap_or("?"),
        d.run_id
    );

    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let guard = waitset.attach_notification(&listener)?;
    let mut answered = 0u64;
    let mut done = false;
    while !done {
        if o.blocking {
            let r = waitset.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        let _ = listener.try_wait(|_| {});
                    }
                    CallbackProgression::Continue
                },
                Duration::from_secs(5),
            )?;
            if r != WaitSetRunResult::AllEventsHandled {
                return Err(format!("waitset returned {r:?}").into());
            }
        }
        while let Some(s) = out_sub.receive()? {
            let t_recv_ns = now_ns();
            let y: PlantOutput = *s.payload();
            drop(s); // return the sample to the publisher's pool early
            y.check()?;
            let last = y.flags & OUTPUT_FLAG_LAST != 0;
            let cmd = Command {
                run_id: y.run_id,
                seq: y.seq,
                t_recv_ns,
                t_pub_ns: now_ns(),
                compute_ns: 0,
                n_inputs: 1,
                flags: if last { COMMAND_FLAG_LAST } else { 0 },
                v: [-y.y[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            };
            cmd_pub.loan_uninit()?.write_payload(cmd).send()?;
            notifier.notify()?;
            answered += 1;
            done |= last;
        }
    }
    println!("controller: answered {answered} samples");
    Ok(())
}

fn hold(o: &Opts) -> Result<(), Box<dyn core::error::Error>> {
    let names = ServiceNames::new(&o.loop_name)?;
    let node = node(o, "pingpong-hold")?;
    let out_svc = services::PLANT_OUTPUT
        .apply(
            node.service_builder(names.plant_output())
                .publish_subscribe::<PlantOutput>(),
        )
        .open_or_create()?;
    let _publisher = out_svc.publisher_builder().create()?;
    println!(
        "hold: pid {} holds {}",
        std::process::id(),
        names.plant_output()
    );
    loop {
        std::thread::sleep(Duration::from_secs(1));
    }
}

fn second_plant(o: &Opts) -> Result<(), Box<dyn core::error::Error>> {
    let names = ServiceNames::new(&o.loop_name)?;
    let node = node(o, "pingpong-second")?;
    let out_svc = services::PLANT_OUTPUT
        .apply(
            node.service_builder(names.plant_output())
                .publish_subscribe::<PlantOutput>(),
        )
        .open_or_create()?;
    println!(
        "second-plant: the service has {} publisher(s)",
        out_svc.dynamic_config().number_of_publishers()
    );
    out_svc.dynamic_config().list_publishers(|p| {
        println!("second-plant:   publisher of node {}", p.node_id.value());
        CallbackProgression::Continue
    });
    match out_svc.publisher_builder().create() {
        Ok(_) => println!("second-plant: publisher created (nobody else publishes)"),
        Err(e) => println!("second-plant: refused: {e:?}"),
    }
    Ok(())
}

fn nodes(o: &Opts) -> Result<(), Box<dyn core::error::Error>> {
    let config = config(o)?;
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        match &state {
            NodeState::Alive(v) => println!(
                "nodes: alive {} {:?}",
                v.id().value(),
                v.details().as_ref().map(|d| d.name().as_str().to_owned())
            ),
            NodeState::Dead(v) => {
                println!(
                    "nodes: dead  {} {:?}",
                    v.id().value(),
                    v.details().as_ref().map(|d| d.name().as_str().to_owned())
                );
                dead.push(v.clone());
            }
            NodeState::Inaccessible(id) => println!("nodes: inaccessible {}", id.value()),
            NodeState::Undefined(id) => println!("nodes: undefined {}", id.value()),
        }
        CallbackProgression::Continue
    })?;
    if o.cleanup {
        for v in dead {
            match v.try_remove_stale_resources() {
                Ok(()) => println!("nodes: removed stale resources"),
                Err(e) => println!("nodes: cleanup failed: {e:?}"),
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let o = match parse() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let r = match o.role.as_str() {
        "plant" => plant(&o),
        "controller" => controller(&o),
        "hold" => hold(&o),
        "second-plant" => second_plant(&o),
        "nodes" => nodes(&o),
        r => Err(format!("unknown role {r}").into()),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}: {e}", o.role);
            ExitCode::FAILURE
        }
    }
}
