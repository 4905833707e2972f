//! `fuzzloop run --transport udp|uds` end to end: the real daemons over real UDP and Unix
//! datagram sockets (the transport seam of issue 4). A lockstep run over each socket transport
//! equals `fuzzloop sim` with the same config to 1e-9 in every trace column — the regression test
//! that the socket path changes nothing — and leaves no socket file behind.

use fuzzloop_tests::run::{Isolation, run_to_end};
use fuzzloop_tools::runner::trace::Trace;
use fuzzloop_tools::sim::{self, SimSettings};
use fuzzloop_transport::socket::ENV_SOCKET_DIR;
use std::path::Path;
use std::time::Duration;

fn lockstep_equals_sim(transport: &str) {
    let iso = Isolation::new(&format!("sock_{transport}"));
    let out = iso.dir.join("out");
    // Short: a Unix socket path has at most 107 bytes.
    let sockets = std::env::temp_dir().join(format!("fzs{}{transport}", std::process::id()));
    let _ = std::fs::remove_dir_all(&sockets);
    std::fs::create_dir_all(&sockets).unwrap();
    let mut cmd = iso.fuzzloop_run(&[
        "--transport",
        transport,
        "--lockstep",
        "--duration",
        "1s",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    cmd.env(ENV_SOCKET_DIR, &sockets);
    let f = run_to_end(cmd, Duration::from_secs(120));
    assert_eq!(
        f.code(),
        Some(0),
        "{transport}: fuzzloop run failed\nstdout:\n{}\nstderr:\n{}",
        f.stdout,
        f.stderr
    );
    assert!(
        f.stderr.contains(&format!(", {transport}, wait")),
        "{}",
        f.stderr
    );

    let report = fuzzloop_tests::run::read_report(&out);
    assert_eq!(
        report["transport"], transport,
        "report.json names the transport"
    );
    let run = Trace::read_csv_file(&out.join("trace.csv")).expect("trace.csv");
    let cfg = sim::load_path(&out.join("config.toml")).expect("config.toml");
    let settings = SimSettings::new(&cfg.file, None, None).expect("settings");
    let sim = sim::run(&cfg, &settings).expect("sim").trace;
    assert_eq!(run.columns(), sim.columns());
    assert_eq!((run.len(), sim.len()), (1000, 1000));
    for (c, name) in run.columns().iter().enumerate() {
        for (k, (a, b)) in run.rows().zip(sim.rows()).enumerate() {
            assert!(
                (a[c] - b[c]).abs() <= 1e-9,
                "{transport}: column {name}, tick {k}: run {} vs sim {}",
                a[c],
                b[c]
            );
        }
    }
    let left: Vec<_> = std::fs::read_dir(&sockets)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "{transport}: files left: {left:?}");
    let _ = std::fs::remove_dir_all(&sockets);
    assert!(!Path::new(&sockets).exists());
    iso.cleanup();
}

#[test]
fn lockstep_over_udp_and_uds_equals_sim() {
    // One test, one transport after the other: the daemons pin cores.
    lockstep_equals_sim("udp");
    lockstep_equals_sim("uds");
}
