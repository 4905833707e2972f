//! Hostile input, part 2 (issue 14): a peer that floods, and a same-user process that creates a
//! loop's services first with other settings. Real processes over real iceoryx2 shared memory.
//!
//! - **A flood.** `fuzzloop run --plant external` (in lockstep) with the injector as its plant
//!   ([`FakePlant`], example 1's `PlantSim` on the injector's side). Besides each tick's good
//!   telemetry sample the injector publishes [`FLOOD`] more: repeats of the tick (carrying
//!   [`MARKER`]), ticks beyond the run (`seq` ≥ N) and `seq = u64::MAX - j`. `trace.csv` must
//!   have exactly N rows (row k is tick k), no marker, and report.json one `dropped_samples`
//!   fault counting every flood sample. That the recording's memory is bounded (room for N
//!   samples, whatever came) is the recorder's unit test
//!   (`a_flood_is_bounded_to_one_sample_per_tick_and_counted`): an RSS figure would not tell a
//!   few thousand samples from none.
//! - **A flood of plant output.** A real `controller-daemon` (lockstep) with the injector as
//!   its plant: before each tick's good sample, [`OUTPUT_FLOOD`] bad ones (repeats of the last
//!   tick, another run's, a non-finite y, tick 0 again). Every tick is answered, controller.csv
//!   has exactly one row per tick, and each bad sample read is counted by its reason in
//!   controller.json's `rejected`.
//! - **A squatter.** The test process creates one service of the loop first, with the right
//!   payload type but one setting other than PROTOCOL.md §2's (more publishers, a larger buffer
//!   or history, more nodes, no safe overflow; more notifiers or listeners, a larger event id, a
//!   deadline, on the event services). iceoryx2 lets the daemon open it (it checks an opener's
//!   values only as lower bounds); the daemon must refuse with exit 1 before any tick, naming
//!   the service and the setting.

use fuzzloop_protocol::services::{self, EventSettings, PubSubSettings};
use fuzzloop_protocol::{
    Command, ControllerHello, PlantDescriptor, PlantOutput, ServiceNames, Telemetry,
};
use fuzzloop_tests::daemon::{Csv, Daemon, World, fault, report};
use fuzzloop_tests::inject::{FakePlant, MARKER, example1_fake_plant};
use iceoryx2::prelude::*;
use std::time::Duration;

/// Flood samples the injector publishes per tick, besides the good one.
const FLOOD: u64 = 20;
/// The run's ticks (400 ms at 1 ms).
const TICKS: u64 = 400;
const PERIOD_NS: u64 = 1_000_000;
const PERIOD_S: f64 = 0.001;

/// The injector as a lockstep plant of Example 1 (K = 10) on `w`'s loop, run `run_id`,
/// connected to the real daemon `peer` (whose stderr a failure shows).
fn lockstep_plant(w: &World, run_id: u64, peer: &Daemon) -> (FakePlant, fuzzloop_models::PlantSim) {
    example1_fake_plant(
        &w.options(),
        run_id,
        PERIOD_NS,
        10,
        true,
        Duration::from_secs(30),
    )
    .unwrap_or_else(|e| panic!("injector: {e}\npeer stderr:\n{}", peer.stderr()))
}

/// The command answering tick `k`, waited for up to 5 s (a failure shows `peer`'s stderr).
fn command_for(fp: &mut FakePlant, k: u64, seen: &mut Vec<Command>, peer: &Daemon) -> Command {
    let until = fuzzloop_rt::clock::monotonic_ns() + 5_000_000_000;
    fp.command_for(k, until, seen)
        .unwrap()
        .unwrap_or_else(|| panic!("no command for tick {k}\n{}", peer.stderr()))
}

#[test]
fn a_telemetry_flood_leaves_one_row_per_tick_and_is_counted() {
    let w = World::new("flood");
    let out = w.out("run");
    let mut cmd = w.command("fuzzloop");
    cmd.args([
        "run",
        "--plant",
        "external",
        "--example",
        "1",
        "--lockstep",
        "--period",
        "1ms",
        "--duration",
        "400ms",
        "--no-plots",
        "--plant-timeout",
        "30s",
        "--loop-name",
        &w.name,
    ])
    .arg("--out")
    .arg(&out);
    let run = Daemon::spawn("fuzzloop", cmd);

    let run_id = 0x0f10_0d00_0000_0001;
    let (mut fp, mut plant) = lockstep_plant(&w, run_id, &run);
    let n = plant.n_inputs();
    let ns = plant.state_len();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut seen = Vec::new();
    let mut flooded = 0u64;
    for k in 0..TICKS {
        // Paced at 1 ms, so that the recorder's 1024-deep queue never overflows.
        FakePlant::sleep_until(fp.deadline_ns(k));
        // The tick's good telemetry (v: the command held from the last tick), then the flood,
        // all before the tick's output: everything is queued before the controller's last
        // answer, so before `run` stops its recorder.
        let mut t = Telemetry {
            run_id,
            seq: k,
            t_plant_s: k as f64 * PERIOD_S,
            n_states: ns as u32,
            n_inputs: n as u32,
            ..Default::default()
        };
        t.x[..ns].copy_from_slice(plant.state());
        t.v[..n].copy_from_slice(&v);
        t.u[..n].copy_from_slice(&u);
        fp.publish_telemetry(&t).unwrap();
        for j in 0..FLOOD {
            let mut f = t;
            match j % 3 {
                0 => f.x[0] = MARKER,
                1 => f.seq = TICKS + k * FLOOD + j,
                _ => f.seq = u64::MAX - j,
            }
            fp.publish_telemetry(&f).unwrap();
            flooded += 1;
        }
        plant.output(&mut y);
        let sample = fp.output(k, &y, k + 1 == TICKS);
        fp.publish(&sample).unwrap();
        let c = command_for(&mut fp, k, &mut seen, &run);
        v.copy_from_slice(&c.v[..n]);
        plant.advance(k as f64 * PERIOD_S, PERIOD_S, &v, &mut u);
    }
    // Samples still queued when their publisher goes are lost (PROTOCOL.md section 8).
    std::thread::sleep(Duration::from_millis(100));
    let done = run.finish(Duration::from_secs(60));
    drop(fp);
    assert_eq!(done.code(), Some(0), "run stderr:\n{}", done.stderr);

    let trace = Csv::read(&out.join("trace.csv"));
    assert_eq!(trace.rows.len() as u64, TICKS, "one row per tick");
    assert!(trace.has("x11"), "the telemetry is in the trace");
    let t = trace.col("t");
    for (k, tk) in t.iter().enumerate() {
        assert!(
            (tk - k as f64 * PERIOD_S).abs() < 1e-9,
            "row {k} is tick {k}: t = {tk}"
        );
    }
    assert!(
        trace.col("x11").iter().all(|x| *x != MARKER),
        "a repeat replaced a tick's first sample"
    );
    let telemetry = Csv::read(&out.join("telemetry.csv"));
    assert_eq!(telemetry.rows.len() as u64, TICKS);
    let r = report(&out);
    let f = fault(&r, "dropped_samples").unwrap_or_else(|| panic!("no fault: {}", r["faults"]));
    assert_eq!(f["count"], flooded, "{f}");
    let detail = f["detail"].as_str().unwrap();
    let repeats = TICKS * FLOOD.div_ceil(3);
    assert!(
        detail.contains(&format!(
            "out_of_run {}, duplicate {repeats}",
            flooded - repeats
        )),
        "{detail}"
    );
    assert_eq!(r["late_commands"], 0, "{r}");
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

/// Bad plant-output samples per tick, before the good one.
const OUTPUT_FLOOD: u64 = 24;

#[test]
fn a_plant_output_flood_is_rejected_and_every_tick_still_answered() {
    // The controller's receiving side: each tick, the plant publishes a burst of bad samples
    // (repeats of the last tick, another run's, non-finite, tick 0 again) and then the good one.
    // The controller reads at most OUTPUT_DRAIN_MAX a wake-up, rejects and counts every bad
    // one it reads, answers every good one, and records one row per tick.
    let w = World::new("oflood");
    let out = w.out("ctl");
    let ctl = w.daemon(
        "controller-daemon",
        &out,
        &[
            "--example",
            "1",
            "--lockstep",
            "--period",
            "1ms",
            "--duration",
            "400ms",
            "--plant-timeout",
            "30s",
        ],
    );
    let run_id = 0x0f10_0d00_0000_0002;
    let (mut fp, mut plant) = lockstep_plant(&w, run_id, &ctl);
    let n = plant.n_inputs();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut seen = Vec::new();
    let mut flooded = 0u64;
    let mut prev: Option<PlantOutput> = None;
    let first = fp.output(0, &vec![0.0; n], false);
    for k in 0..TICKS {
        // Not before the tick's deadline (an earlier sample is `future`).
        FakePlant::sleep_until(fp.deadline_ns(k));
        plant.output(&mut y);
        let good = fp.output(k, &y, k + 1 == TICKS);
        for j in 0..OUTPUT_FLOOD {
            let mut b = good;
            match (j % 4, prev) {
                (0, Some(p)) => b = p,
                (2, _) => b.y[0] = f64::NAN,
                (3, _) if k >= 2 => b = first,
                _ => b.run_id ^= 1,
            }
            fp.publish(&b).unwrap();
            flooded += 1;
        }
        fp.publish(&good).unwrap();
        let c = command_for(&mut fp, k, &mut seen, &ctl);
        v.copy_from_slice(&c.v[..n]);
        plant.advance(k as f64 * PERIOD_S, PERIOD_S, &v, &mut u);
        prev = Some(good);
    }
    let done = ctl.finish(Duration::from_secs(60));
    drop(fp);
    assert_eq!(done.code(), Some(0), "controller stderr:\n{}", done.stderr);
    let rows = Csv::read(&out.join("controller.csv")).rows.len() as u64;
    assert_eq!(rows, TICKS, "one row per answered tick");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("controller.json")).unwrap())
            .unwrap();
    let rejected: u64 = j["rejected"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert!(
        rejected > 0 && rejected <= flooded,
        "{rejected} rejected of {flooded} flooded: {}",
        j["rejected"]
    );
    for kind in ["duplicate", "foreign_run", "non_finite"] {
        assert!(
            j["rejected"][kind].as_u64().unwrap() > 0,
            "{kind}: {}",
            j["rejected"]
        );
    }
    assert!(w.leftovers().is_empty(), "{:?}", w.leftovers());
}

/// Which fuzzloop process opens the squatted service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Opener {
    Controller,
    Plant,
    /// `fuzzloop run --plant external`'s telemetry recorder.
    Recorder,
}

/// A squat: creates one service of loop `names` on `node` with other settings, and holds it.
type Squat = fn(&Node<ipc::Service>, &ServiceNames) -> Box<dyn std::any::Any>;

fn pubsub_squat<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    s: PubSubSettings,
) -> Box<dyn std::any::Any> {
    Box::new(
        s.apply(node.service_builder(name).publish_subscribe::<T>())
            .create()
            .expect("the squatting service"),
    )
}

fn event_squat(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    s: EventSettings,
    more: fn(
        iceoryx2::service::builder::event::Builder<ipc::Service>,
    ) -> iceoryx2::service::builder::event::Builder<ipc::Service>,
) -> Box<dyn std::any::Any> {
    Box::new(
        more(s.apply(node.service_builder(name).event()))
            .create()
            .expect("the squatting service"),
    )
}

/// The squats: one setting each, on every kind of service, more than the case.
fn squats() -> Vec<(&'static str, Opener, &'static str, &'static str, Squat)> {
    let mut all = pubsub_squats();
    all.extend(event_squats());
    all.extend(telemetry_squats());
    all
}

/// Squats of the controller's publish-subscribe services.
fn pubsub_squats() -> Vec<(&'static str, Opener, &'static str, &'static str, Squat)> {
    use services::*;
    vec![
        (
            "pub2",
            Opener::Controller,
            "command",
            "allows 2 publishers; fuzzloop needs exactly 1",
            |n, s| {
                pubsub_squat::<Command>(
                    n,
                    s.command(),
                    PubSubSettings {
                        max_publishers: 2,
                        ..COMMAND
                    },
                )
            },
        ),
        (
            "buf64",
            Opener::Controller,
            "plant-output",
            "has a subscriber buffer of 64 samples; fuzzloop needs exactly 4",
            |n, s| {
                let v = PubSubSettings {
                    subscriber_max_buffer_size: 64,
                    ..PLANT_OUTPUT
                };
                pubsub_squat::<PlantOutput>(n, s.plant_output(), v)
            },
        ),
        (
            "hist4",
            Opener::Controller,
            "hello",
            "has a history of 4 samples; fuzzloop needs exactly 1",
            |n, s| {
                pubsub_squat::<ControllerHello>(
                    n,
                    s.hello(),
                    PubSubSettings {
                        history_size: 4,
                        ..HELLO
                    },
                )
            },
        ),
        (
            "nodes",
            Opener::Controller,
            "descriptor",
            "allows 64 nodes; fuzzloop needs exactly 8",
            |n, s| {
                let v = PubSubSettings {
                    max_nodes: 64,
                    ..DESCRIPTOR
                };
                pubsub_squat::<PlantDescriptor>(n, s.descriptor(), v)
            },
        ),
    ]
}

/// Squats of the event services.
fn event_squats() -> Vec<(&'static str, Opener, &'static str, &'static str, Squat)> {
    use services::*;
    vec![
        (
            "notif2",
            Opener::Controller,
            "command-event",
            "allows 2 notifiers; fuzzloop needs exactly 1",
            |n, s| {
                let v = EventSettings {
                    max_notifiers: 2,
                    ..COMMAND_EVENT
                };
                event_squat(n, s.command_event(), v, |b| b)
            },
        ),
        (
            "deadline",
            Opener::Controller,
            "plant-output-event",
            "has a deadline of",
            |n, s| {
                event_squat(n, s.plant_output_event(), PLANT_OUTPUT_EVENT, |b| {
                    b.deadline(Duration::from_millis(5))
                })
            },
        ),
        (
            "deadev",
            Opener::Plant,
            "command-event",
            "sends a notifier-dead event (id 7); fuzzloop needs none",
            |n, s| {
                event_squat(n, s.command_event(), COMMAND_EVENT, |b| {
                    b.notifier_dead_event(EventId::new(7))
                })
            },
        ),
    ]
}

/// Squats of the telemetry service (the plant's and the recorder's side).
fn telemetry_squats() -> Vec<(&'static str, Opener, &'static str, &'static str, Squat)> {
    use services::*;
    vec![
        (
            "tsubs",
            Opener::Plant,
            "telemetry",
            "allows 8 subscribers; fuzzloop needs exactly 4",
            |n, s| {
                pubsub_squat::<Telemetry>(
                    n,
                    s.telemetry(),
                    PubSubSettings {
                        max_subscribers: 8,
                        ..TELEMETRY
                    },
                )
            },
        ),
        (
            "rec",
            Opener::Recorder,
            "telemetry",
            "allows 2 publishers; fuzzloop needs exactly 1",
            |n, s| {
                pubsub_squat::<Telemetry>(
                    n,
                    s.telemetry(),
                    PubSubSettings {
                        max_publishers: 2,
                        ..TELEMETRY
                    },
                )
            },
        ),
    ]
}

#[test]
fn a_service_created_first_with_other_settings_is_refused_naming_the_setting() {
    for (tag, opener, service, setting, squat) in squats() {
        let w = World::new(&format!("sq{tag}"));
        // Through the daemons' own path, so that the domain's node counter is 0600 (issue 14).
        let node = w
            .options()
            .create_node("fuzzloop-test-squatter")
            .expect("a node of the test");
        let names = ServiceNames::new(&w.name).unwrap();
        let _held = squat(&node, &names);
        let out = w.out("out");
        let (bin, mut cmd) = match opener {
            Opener::Controller => ("controller-daemon", w.command("controller-daemon")),
            Opener::Plant => ("plant-daemon", w.command("plant-daemon")),
            Opener::Recorder => ("fuzzloop", w.command("fuzzloop")),
        };
        if opener == Opener::Recorder {
            cmd.args(["run", "--plant", "external", "--no-plots"]);
        }
        cmd.args(["--example", "1", "--duration", "1s", "--loop-name", &w.name])
            .arg("--out")
            .arg(&out);
        if opener == Opener::Controller {
            cmd.args(["--plant-timeout", "2s"]);
        }
        let done = Daemon::spawn(bin, cmd).finish(Duration::from_secs(60));
        let want = format!("service `fuzzloop/{}/{service}` {setting}", w.name);
        assert!(
            done.stderr.contains(&want) && done.stderr.contains("(PROTOCOL.md §2)"),
            "{tag}: {bin}'s stderr lacks `{want}`:\n{}",
            done.stderr
        );
        assert_eq!(done.code(), Some(1), "{tag}: {}", done.stderr);
        let refusals = done.stderr.lines().filter(|l| l.contains(&want)).count();
        assert_eq!(refusals, 1, "{tag}: one line: {}", done.stderr);
        for f in ["controller.csv", "plant.csv", "trace.csv"] {
            assert!(!out.join(f).exists(), "{tag}: no tick ran, yet {f} exists");
        }
    }
}
