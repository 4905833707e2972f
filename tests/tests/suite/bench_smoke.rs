//! `fuzzloop bench --quick` end to end, as CI runs it (issue 4's acceptance): the real `fuzzloop`
//! starts its `fuzzloop-bench-peer` processes and the real daemons over iceoryx2, UDP, Unix
//! datagram sockets and zenoh (issue 12: `zenoh-spin`, `zenoh-predict`, `zenoh-blocking`). The test checks that every transport-wait pair produced counts and percentiles
//! in every part, that `bench.json` parses with contract.md's keys, that the logs and the plot are
//! written, and that no socket or shared-memory file is left behind. Issue 15's parts: the stall
//! floor (`stall_floor`: each loop core alone and both at once, gap percentiles that rise, rates
//! per second that fall with the threshold) and the RT matrix (`rt_matrix`: quick's four settings
//! with the loop fields, their late commands within their ticks, the PM QoS asked for and whether
//! it was held; `rt-matrix.png`). Issue 16's payload sweep (`payload_sweep`: every size for
//! iceoryx2 and UDS, UDP up to its datagram limit; `payload-sweep.png`). It checks no speed figure:
//! the machines are noisy.

use fuzzloop_rt::latency::read_interval_log_file;
use fuzzloop_tests::run::{Isolation, is_global_mgmt, run_bins, run_to_end};
use fuzzloop_transport::socket::ENV_SOCKET_DIR;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

/// One bench at a time: its processes pin cores.
static SERIAL: Mutex<()> = Mutex::new(());

/// A short socket directory of the test's own (a Unix socket path has at most 107 bytes; the
/// scratch directory's path is too long for it).
fn socket_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fzb{}{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const PAIRS: [&str; 12] = [
    "iceoryx2-spin",
    "iceoryx2-predict",
    "iceoryx2-blocking",
    "udp-spin",
    "udp-predict",
    "udp-blocking",
    "uds-spin",
    "uds-predict",
    "uds-blocking",
    "zenoh-spin",
    "zenoh-predict",
    "zenoh-blocking",
];
const P_KEYS: [&str; 7] = ["p50", "p90", "p99", "p999", "p9999", "max", "count"];

/// `stall_floor`: `core0`, `core1` and `both`, each with gap percentiles and rates over the
/// thresholds that are finite and fall as the threshold rises.
fn check_floor(v: &Value) {
    let f = v["stall_floor"].as_object().expect("stall_floor");
    let keys: Vec<&str> = f.keys().map(String::as_str).collect();
    assert_eq!(keys, ["both", "core0", "core1"]);
    for (k, e) in f {
        check_p(&e["gaps"], &format!("stall_floor.{k}.gaps"));
        let r = |t: &str| {
            let x = e["per_s_over"][t]
                .as_f64()
                .unwrap_or_else(|| panic!("stall_floor.{k}.per_s_over.{t}: {e}"));
            assert!(x.is_finite() && x >= 0.0, "{k}.{t}: {x}");
            x
        };
        assert!(
            r("20us") >= r("100us") && r("100us") >= r("500us"),
            "{k}: {e}"
        );
    }
}

/// A P object with every key, a positive count, and percentiles that rise (p50 > 0).
fn check_p(v: &Value, what: &str) {
    for k in P_KEYS {
        assert!(
            v[k].as_u64().is_some(),
            "{what}.{k} missing or not an integer: {v}"
        );
    }
    assert!(v["count"].as_u64().unwrap() > 0, "{what}: no samples: {v}");
    assert!(v["p50"].as_u64().unwrap() > 0, "{what}: p50 is 0: {v}");
    let q: Vec<u64> = P_KEYS[..6].iter().map(|k| v[k].as_u64().unwrap()).collect();
    assert!(
        q.windows(2).all(|w| w[0] <= w[1]),
        "{what}: not monotonic: {v}"
    );
}

/// The sizes of the payload sweep, as bench.json keys them (issue 16).
const PAYLOAD_SIZES: [&str; 5] = ["64", "4096", "65536", "1048576", "4194304"];

/// `payload_sweep`: every size for iceoryx2 and UDS with a one-way P; UDP measured up to its
/// datagram limit and `null` with a reason beyond; the memcpy floor, the plot, the table, the
/// 1 MiB target (its value, not whether it is met: that is a speed figure).
fn check_payload(v: &Value, out: &Path) {
    let sw = v["payload_sweep"].as_object().expect("payload_sweep");
    let keys: Vec<&str> = sw.keys().map(String::as_str).collect();
    assert_eq!(keys, ["iceoryx2", "udp", "uds"]);
    for size in PAYLOAD_SIZES {
        for t in ["iceoryx2", "uds"] {
            check_p(
                &sw[t][size]["one_way"],
                &format!("payload_sweep.{t}.{size}"),
            );
        }
        let udp = &sw["udp"][size];
        if size.parse::<usize>().unwrap() <= 65_507 {
            check_p(&udp["one_way"], &format!("payload_sweep.udp.{size}"));
        } else {
            assert!(udp["one_way"].is_null(), "udp {size}: {udp}");
            assert!(
                udp["not_applicable"].as_str().is_some(),
                "udp {size}: {udp}"
            );
        }
        check_p(
            &v["payload_memcpy"][size],
            &format!("payload_memcpy.{size}"),
        );
    }
    assert_eq!(
        sw["iceoryx2"].as_object().unwrap().len(),
        PAYLOAD_SIZES.len()
    );
    let png = std::fs::read(out.join("payload-sweep.png")).expect("the payload plot");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    assert!(md.contains("### Payload sweep"), "{md}");
    assert!(md.contains("Crossover"), "{md}");
    let t = v["targets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"].as_str().is_some_and(|n| n.contains("1 MiB")))
        .expect("the 1 MiB target");
    assert!(t["value"].as_f64().is_some_and(|r| r > 0.0), "{t}");
}

fn bench(iso: &Isolation, sockets: &Path, args: &[&str]) -> Value {
    let out = iso.dir.join("bench");
    let mut cmd = Command::new(&run_bins().fuzzloop);
    cmd.arg("bench")
        .args(["--out", out.to_str().unwrap()])
        .args(args)
        .env(fuzzloop_tests::run::ENV_PREFIX, &iso.prefix)
        .env(fuzzloop_tests::run::ENV_ROOT, &iso.root)
        .env(ENV_SOCKET_DIR, sockets)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let f = run_to_end(cmd, Duration::from_secs(240));
    assert_eq!(
        f.code(),
        Some(0),
        "fuzzloop bench failed\nstdout:\n{}\nstderr:\n{}",
        f.stdout,
        f.stderr
    );
    assert_eq!(f.last_line(), format!("wrote {}", out.display()));
    assert!(f.stdout.contains("this will take about"), "{}", f.stdout);
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let v: Value = serde_json::from_str(&text).expect("bench.json parses");
    assert_eq!(v["schema_version"], fuzzloop_tools::bench::SCHEMA_VERSION);
    // The table was printed and written.
    assert!(f.stdout.contains("| pair | phase | p50 |"), "{}", f.stdout);
    assert!(out.join("bench.md").is_file());
    let png = std::fs::read(out.join("bench-percentiles.png")).expect("the plot");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    v
}

/// `machine` and `settings`: the machine named, the quick plan's settings, the RT fields.
fn check_machine_and_settings(v: &Value) {
    for k in ["cpus", "cpu_model", "kernel"] {
        assert!(!v["machine"][k].is_null(), "machine.{k}");
    }
    let s = &v["settings"];
    assert_eq!(s["period_s"].as_f64(), Some(0.001));
    assert!(s["duration_s_per_loop"].as_f64().unwrap() > 0.0);
    assert_eq!(s["cores"].as_array().map(|c| c.len()), Some(2));
    for k in ["cores", "fifo_priority", "mlockall", "refused"] {
        assert!(s["rt"].get(k).is_some(), "settings.rt.{k}");
    }
}

/// `pingpong` and `loop`: all nine pairs with counts and percentiles in every phase, each
/// matching its HdrHistogram log; each loop run's directory keeps its report and logs, not its
/// traces.
fn check_pairs(v: &Value, out: &Path) {
    assert_eq!(v["pingpong"].as_object().unwrap().len(), PAIRS.len());
    assert_eq!(v["loop"].as_object().unwrap().len(), PAIRS.len());
    for pair in PAIRS {
        let pp = &v["pingpong"][pair];
        check_p(&pp["rtt"], &format!("pingpong.{pair}.rtt"));
        check_p(&pp["one_way"], &format!("pingpong.{pair}.one_way"));
        let l = &v["loop"][pair];
        for phase in ["wake", "y_oneway", "compute", "v_oneway", "control_delay"] {
            // The daemons report no one-way latency over zenoh (two hosts may have two clocks):
            // those phases are empty; the round trip (`control_delay`) is there.
            if pair.starts_with("zenoh") && phase.ends_with("oneway") {
                assert_eq!(l[phase]["count"], 0, "loop.{pair}.{phase}: {l}");
                continue;
            }
            check_p(&l[phase], &format!("loop.{pair}.{phase}"));
        }
        assert!(l["ticks"].as_u64().unwrap() > 0, "{pair}: {l}");
        assert!(l["late_commands"].as_u64().is_some(), "{pair}");
        for who in ["plant", "controller"] {
            assert!(
                l["cpu_pct"][who].as_f64().is_some_and(|c| c > 0.0),
                "loop.{pair}.cpu_pct.{who}: {l}"
            );
        }
        let log = out.join("hlog").join(format!("pingpong-{pair}.hlog"));
        let tags = read_interval_log_file(&log)
            .unwrap()
            .percentiles_by_tag()
            .unwrap();
        assert_eq!(
            tags["rtt"].count,
            pp["rtt"]["count"].as_u64().unwrap(),
            "{pair}"
        );
        // The loop run's directory keeps its report and logs; its per-tick traces were read
        // and removed (no --keep-traces).
        let run_dir = out.join("loop").join(pair).join("round-1");
        for f in ["report.json", "plant.hlog", "controller.hlog", "plant.json"] {
            assert!(run_dir.join(f).is_file(), "{pair}: {f} kept");
        }
        for f in ["trace.csv", "plant.csv", "controller.csv"] {
            assert!(!run_dir.join(f).exists(), "{pair}: {f} removed");
        }
        let log = out.join("hlog").join(format!("loop-{pair}.hlog"));
        let tags = read_interval_log_file(&log)
            .unwrap()
            .percentiles_by_tag()
            .unwrap();
        assert_eq!(
            tags["control_delay"].count,
            l["control_delay"]["count"].as_u64().unwrap(),
            "{pair}"
        );
    }
}

/// `rt_matrix`: --quick's four settings with the loop fields, their late commands within their
/// ticks, the PM QoS asked for and whether it was held; `rt-matrix.png`.
fn check_rt_matrix(v: &Value, out: &Path) {
    let m = v["rt_matrix"].as_object().expect("rt_matrix");
    let keys: Vec<&str> = m.keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        ["full-spin", "pmqos-0", "pmqos-0+fifo+mlockall", "pmqos-off"]
    );
    for (k, e) in m {
        for phase in ["wake", "y_oneway", "compute", "v_oneway", "control_delay"] {
            check_p(&e[phase], &format!("rt_matrix.{k}.{phase}"));
        }
        let ticks = e["ticks"].as_u64().unwrap();
        let late = e["late_commands"].as_u64().unwrap();
        assert!(ticks > 0 && late <= ticks, "{k}: {late} late of {ticks}");
        assert!(
            e["control_delay"]["count"].as_u64().unwrap() <= ticks,
            "{k}: at most one control delay a tick: {e}"
        );
        assert_eq!(
            e["runs"].as_array().map(Vec::len),
            Some(1),
            "{k}: one round"
        );
        for who in ["plant", "controller"] {
            let c = e["cpu_pct"][who].as_f64().unwrap();
            assert!(c.is_finite() && c > 0.0, "rt_matrix.{k}.cpu_pct.{who}: {c}");
        }
        let asked = e["pm_qos_us"].as_i64();
        assert_eq!(
            asked,
            e["rt"]["pm_qos_us"].as_i64(),
            "{k}: asked = reported"
        );
        let held = e["rt"]["pm_qos_held"].as_bool().expect("pm_qos_held");
        let refused = e["rt"]["refused"].as_array().unwrap();
        if asked.is_some() {
            assert!(
                held || refused
                    .iter()
                    .any(|r| r.as_str().unwrap().contains("PM QoS")),
                "{k}: held, or its refusal reported: {e}"
            );
        } else {
            assert!(!held, "{k}: off holds nothing");
        }
        assert_eq!(e["machine_pm_qos_us"].as_array().map(Vec::len), Some(1));
    }
    assert_eq!(m["pmqos-0"]["pm_qos_us"].as_i64(), Some(0));
    assert!(m["pmqos-off"]["pm_qos_us"].is_null());
    assert_eq!(m["full-spin"]["wait"], "spin");
    assert_eq!(m["full-spin"]["spin_window_s"].as_f64(), Some(0.001));
    let png = std::fs::read(out.join("rt-matrix.png")).expect("the RT matrix plot");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
}

/// No socket file left in `sockets` and no shared memory of the loops'.
fn check_nothing_left(iso: &Isolation, sockets: &Path) {
    let left: Vec<_> = std::fs::read_dir(sockets)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "socket files left: {left:?}");
    let shm: Vec<String> = iso
        .shm_entries()
        .into_iter()
        .filter(|n| !is_global_mgmt(n))
        .collect();
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
}

#[test]
fn bench_quick_measures_every_transport_and_wait() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let iso = Isolation::new("bench_smoke");
    let sockets = socket_dir("q");
    let v = bench(&iso, &sockets, &["--quick"]);
    let out = iso.dir.join("bench");

    check_machine_and_settings(&v);
    check_pairs(&v, &out);
    for t in ["iceoryx2", "udp", "uds", "zenoh"] {
        let hot = &v["pingpong_hot"][format!("{t}-spin")];
        check_p(&hot["one_way"], &format!("pingpong_hot.{t}-spin.one_way"));
    }
    check_p(&v["timer_baseline"]["wake"], "timer_baseline.wake");
    check_p(
        &v["timer_baseline"]["wake_sleep_only"],
        "timer_baseline.wake_sleep_only",
    );
    assert!(v.get("sweep").is_none(), "no sweep was asked for");
    // The stall floor: the two loop cores alone, then both.
    check_floor(&v);
    // The RT matrix: --quick's four settings, each with the loop fields.
    check_rt_matrix(&v, &out);
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    for section in [
        "### Stall floor",
        "### Every loop beside the floor",
        "### RT matrix",
    ] {
        assert!(md.contains(section), "bench.md has no {section}");
    }
    assert!(v["targets"].as_array().is_some_and(|t| !t.is_empty()));
    check_payload(&v, &out);
    assert!(v.get("system_size").is_none(), "--quick runs no cost table");
    // Nothing left behind: the socket directories and the loops' shared memory.
    check_nothing_left(&iso, &sockets);
    let _ = std::fs::remove_dir_all(&sockets);
    iso.cleanup();
}

#[test]
fn bench_sweep_reports_each_period() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let iso = Isolation::new("bench_sweep");
    let sockets = socket_dir("s");
    let v = bench(
        &iso,
        &sockets,
        &[
            "--quick",
            "--transports",
            "iceoryx2",
            "--waits",
            "predict",
            "--no-loops",
            "--sweep-period",
            "1ms,500us",
        ],
    );
    let sweep = v["sweep"].as_array().expect("sweep");
    assert_eq!(sweep.len(), 2);
    for (p, period) in sweep.iter().zip([0.001, 0.0005]) {
        assert_eq!(p["period_s"].as_f64(), Some(period));
        assert!(p["ticks"].as_u64().unwrap() > 0, "{p}");
        assert!(p["late_commands"].as_u64().is_some(), "{p}");
        check_p(&p["control_delay"], "sweep.control_delay");
    }
    assert_eq!(v["pingpong"].as_object().unwrap().len(), 1);
    assert!(v["loop"].as_object().unwrap().is_empty());
    assert!(
        v["rt_matrix"].as_object().unwrap().is_empty(),
        "--no-loops runs no matrix"
    );
    check_floor(&v);
    let sw = v["payload_sweep"].as_object().expect("payload_sweep");
    let keys: Vec<&str> = sw.keys().map(String::as_str).collect();
    assert_eq!(keys, ["iceoryx2"], "the payload sweep follows --transports");
    let _ = std::fs::remove_dir_all(&sockets);
    iso.cleanup();
}
