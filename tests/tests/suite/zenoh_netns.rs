//! Issue 12, item 4: two hosts on one machine over zenoh. Two network namespaces joined by a veth
//! pair ([`fuzzloop_tools::netns`]): controller-daemon in side A listens on
//! `tcp/10.201.0.1:PORT`, plant-daemon in side B connects to it, in a time namespace of its own
//! whose `CLOCK_MONOTONIC` is 1000 s ahead, so the two clocks really differ. The daemons reach
//! each other only through the veth addresses.
//!
//! - Example 1 for 5 s across the namespaces: the run ends cleanly, `fuzzloop merge` of the
//!   daemons' files is bounded and tracks as `sim` does (tolerant of load: the tail error within
//!   a bound, not a latency), report.json names the transport, gives round trips, and no
//!   one-way latency (the clocks differ).
//! - The link-down fault: side A's veth end is set down for 100 ms. From the daemons' recorded
//!   files (plant.json's `watchdog`, plant.csv): the plant was safe within K ticks of its last
//!   valid command, applied the safe command (v = 0) while safe, and left the safe state within
//!   1 s of the link coming back.
//!
//! The namespaces need root: without it the tests fail when CI is set (CI runs as root) and are
//! skipped with a loud message otherwise. The namespaces are deleted when a test ends, failing or
//! not (the pair's guard), and stale ones of this prefix are removed first.

use fuzzloop_tests::daemon::{CoreLock, Csv, Daemon, World, bin_dir, plant_summary, report};
use fuzzloop_tools::netns::{self, NetnsPair, Side};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The namespaces' name prefix (`fzn<pid>-<n>a`, `…b`).
const PREFIX: &str = "fzn";
/// The controller's zenoh port on side A (each pair has its own namespaces: no clash).
const PORT: u16 = 7447;
/// The plant's monotonic clock offset, seconds.
const OFFSET_S: i64 = 1000;
/// The watchdog (Example 1's `loop.watchdog_ticks`, the config default).
const K: u64 = 10;

/// A fresh namespace pair, or `None` (with a loud message) when this process is not root and CI
/// is not set; in CI a missing root or `ip` fails the test.
fn pair_or_skip(test: &str) -> Option<NetnsPair> {
    let ip = Command::new("ip")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    if netns::is_root() && ip {
        return Some(NetnsPair::create(PREFIX).unwrap_or_else(|e| panic!("{test}: {e}")));
    }
    let why = if ip {
        "not root (network namespaces need it)"
    } else {
        "no `ip` (iproute2)"
    };
    if std::env::var_os("CI").is_some() {
        panic!("{test}: CI is set but {why}: CI runs as root, and .ci/run installs iproute2");
    }
    eprintln!(
        "\n========================================================================\n\
         SKIPPED {test}: {why}.\n\
         Run as root with iproute2 installed (CI does; with CI set this test fails instead).\n\
         ========================================================================\n"
    );
    None
}

/// Starts `bin` in `side` (the plant with its clock offset), on `w`'s loop over zenoh, writing
/// into `out`, with `args`.
fn daemon_in(
    w: &World,
    pair: &NetnsPair,
    side: Side,
    bin: &str,
    out: &str,
    args: &[&str],
) -> Daemon {
    let endpoint = format!("tcp/{}:{PORT}", netns::ADDR_A);
    let offset = (side == Side::B).then_some(OFFSET_S);
    let mut c = pair.command(side, offset, bin_dir().join(bin));
    c.env("FUZZLOOP_IOX_PREFIX", &w.prefix)
        .env("FUZZLOOP_IOX_ROOT", w.root_arg())
        .env("FUZZLOOP_FLIGHT_DIR", &w.flight)
        .env(
            if side == Side::A {
                "FUZZLOOP_ZENOH_LISTEN"
            } else {
                "FUZZLOOP_ZENOH_CONNECT"
            },
            &endpoint,
        )
        .args(args)
        .args(["--transport", "zenoh", "--loop-name", &w.name, "--out", out])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    Daemon::spawn(bin, c)
}

/// Both daemons across the pair: the controller first (it listens), then the plant.
fn start_across(w: &World, pair: &NetnsPair, out: &str, args: &[&str]) -> (Daemon, Daemon) {
    let ctl = daemon_in(w, pair, Side::A, "controller-daemon", out, args);
    std::thread::sleep(Duration::from_millis(300));
    let plant = daemon_in(w, pair, Side::B, "plant-daemon", out, args);
    (ctl, plant)
}

/// Waits for both to end with exit 0, then `fuzzloop merge --no-plots out` (exit 0).
fn finish_and_merge(w: &World, ctl: Daemon, plant: Daemon, out: &std::path::Path) {
    let p = plant.finish(Duration::from_secs(90));
    let c = ctl.finish(Duration::from_secs(30));
    assert_eq!(p.code(), Some(0), "plant-daemon:\n{}", p.stderr);
    assert_eq!(c.code(), Some(0), "controller-daemon:\n{}", c.stderr);
    let mut merge = w.command("fuzzloop");
    merge.args(["merge", "--no-plots"]).arg(out);
    let m = Daemon::spawn("fuzzloop merge", merge).finish(Duration::from_secs(60));
    assert_eq!(m.code(), Some(0), "{}\n{}", m.stdout, m.stderr);
}

/// `fuzzloop sim --example 1 --duration <d>`'s report.json.
fn sim_report(w: &World, duration: &str) -> serde_json::Value {
    let out = w.out("sim");
    let mut c = w.command("fuzzloop");
    c.args([
        "sim",
        "--example",
        "1",
        "--duration",
        duration,
        "--no-plots",
        "--out",
    ])
    .arg(&out);
    let d = Daemon::spawn("fuzzloop sim", c).finish(Duration::from_secs(60));
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    report(&out)
}

#[test]
fn example1_across_two_namespaces_with_offset_clocks_tracks_as_sim_does() {
    let Some(pair) = pair_or_skip("zenoh_netns::example1_across") else {
        return;
    };
    let _cores = CoreLock::take();
    let w = World::new("zna");
    let out = w.out("across");
    let args = ["--example", "1", "--duration", "5s"];
    let (ctl, plant) = start_across(&w, &pair, &out.display().to_string(), &args);
    finish_and_merge(&w, ctl, plant, &out);
    let r = report(&out);
    assert_eq!(r["transport"], "zenoh", "{}", r["transport"]);
    assert_eq!(r["bounded"], true);
    assert!(r["aborted"].is_null(), "{}", r["aborted"]);
    let sim = sim_report(&w, "5s");
    for (got, want) in r["outputs"]
        .as_array()
        .expect("outputs")
        .iter()
        .zip(sim["outputs"].as_array().expect("sim outputs"))
    {
        // Tolerant of load (late commands move the tail a little): within 50 % of sim's or
        // 0.01 absolute; a loop that does not track is off by orders of magnitude.
        let (g, s) = (
            got["rms_err"].as_f64().unwrap(),
            want["rms_err"].as_f64().unwrap(),
        );
        assert!(
            g <= 1.5 * s + 0.01,
            "{}: tail RMS error {g} against sim's {s}",
            got["name"]
        );
    }
    // Every tick recorded by the plant, and the round trips timed (`control_delay`: from the
    // deadline to the command at the plant, on the plant's clock alone); no one-way latency
    // across two clocks.
    let plant_csv = Csv::read(&out.join("plant.csv"));
    assert_eq!(plant_csv.rows.len(), 5000);
    let lat = &r["latency_ns"];
    assert!(
        lat["control_delay"]["count"].as_u64().unwrap_or(0) > 1000,
        "round trips: {lat}"
    );
    for phase in ["y_oneway", "v_oneway"] {
        assert!(lat[phase].is_null(), "{phase} across offset clocks: {lat}");
    }
}

/// The plant's trip of the link-down (the longest safe episode: a loaded machine may add short
/// ones, `alive`), checked against the daemons' files. `down_for`: how long the link was down.
fn check_link_down_trip(out: &std::path::Path, down_for: Duration) {
    let plant = plant_summary(out);
    let trip = plant
        .watchdog
        .iter()
        .max_by_key(|t| t.recovered_tick.unwrap_or(u64::MAX) - t.tick)
        .unwrap_or_else(|| panic!("no watchdog trip in plant.json: {:?}", plant.watchdog));
    let recovered = trip
        .recovered_tick
        .unwrap_or_else(|| panic!("the plant never left its safe state: {trip:?}"));
    let last_valid = trip
        .last_valid_tick
        .expect("a valid command before the fault");
    assert!(
        trip.ticks_to_safe <= K,
        "safe within K = {K} ticks: {trip:?}"
    );
    assert!(
        recovered - trip.tick >= 50,
        "a 100 ms link-down holds the plant safe for more than 50 ticks: {trip:?}"
    );
    // The link came back at least `down_for` after the last valid command (nothing passes a
    // link that is down), so leaving the safe state within 1 s of that point is within 1 s of
    // the link's return.
    let period_s = plant.period_s;
    let after_up = (recovered - last_valid) as f64 * period_s - down_for.as_secs_f64();
    assert!(
        after_up <= 1.0,
        "left the safe state {after_up:.3} s after the link came back: {trip:?}"
    );
    // plant.csv: the held command until the trip, the safe command (v = 0) from it until the
    // recovery.
    let csv = Csv::read(&out.join("plant.csv"));
    let seq = csv.col("seq");
    for v in ["v1", "v2"] {
        let col = csv.col(v);
        for (k, x) in seq.iter().zip(&col) {
            let k = *k as u64;
            if k >= trip.tick && k < recovered {
                assert_eq!(
                    *x, 0.0,
                    "{v} at tick {k}, safe from {} to {recovered}",
                    trip.tick
                );
            }
        }
        let j = seq
            .iter()
            .position(|s| *s as u64 == recovered + 5)
            .expect("rows after");
        assert_ne!(
            col[j], 0.0,
            "{v} tracks again after the recovery at {recovered}"
        );
    }
}

#[test]
fn a_100_ms_link_down_makes_the_plant_safe_within_k_ticks_and_it_recovers_within_1_s() {
    let Some(pair) = pair_or_skip("zenoh_netns::link_down") else {
        return;
    };
    let _cores = CoreLock::take();
    let w = World::new("znl");
    let out = w.out("linkdown");
    let args = ["--example", "1", "--duration", "5s"];
    let (ctl, mut plant) = start_across(&w, &pair, &out.display().to_string(), &args);
    plant.wait_for_time(2.0, Duration::from_secs(60));
    let t0 = Instant::now();
    pair.set_link(Side::A, false).expect("link down");
    std::thread::sleep(Duration::from_millis(100));
    pair.set_link(Side::A, true).expect("link up");
    let down_for = t0.elapsed();
    finish_and_merge(&w, ctl, plant, &out);
    check_link_down_trip(&out, down_for);
    let r = report(&out);
    let lost = r["faults"]
        .as_array()
        .and_then(|f| f.iter().find(|f| f["kind"] == "controller_lost"))
        .unwrap_or_else(|| panic!("controller_lost in report.json: {}", r["faults"]));
    assert!(lost["ticks_to_safe"].as_u64().unwrap() <= K, "{lost}");
    assert_eq!(
        r["bounded"], true,
        "the plant recovered in time: {}",
        r["aborted"]
    );
}
