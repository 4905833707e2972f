//! Temporary: ping and pong peers in two threads, every transport and wait.
#![cfg(feature = "bench-wip")]
use fuzzloop_tools::bench::{BenchPeerArgs, PeerRole, hist};
use fuzzloop_tools::cli::WaitArg;
use fuzzloop_transport::select::TransportKind;
use std::time::Duration;

#[test]
fn peers() {
    let dir = std::env::temp_dir().join("h7-peers");
    std::fs::create_dir_all(&dir).unwrap();
    let base = |role, t, w, core, out: Option<std::path::PathBuf>| BenchPeerArgs {
        role,
        transport: t,
        wait: w,
        loop_name: format!("tmp-{}-{t}-{w:?}", std::process::id()),
        core,
        n: 2000,
        interval: Duration::from_millis(1),
        spin_window: Duration::from_micros(50),
        duration: Duration::from_secs(2),
        rt: false,
        out,
    };
    let timer = base(PeerRole::Timer, TransportKind::Iceoryx2, WaitArg::Predict, 0, Some(dir.join("timer.hlog")));
    fuzzloop_tools::bench::run_peer(&timer).unwrap();
    for (k, h) in hist::read_log(&dir.join("timer.hlog")).unwrap() {
        let p = hist::percentiles(&h);
        println!("timer {k}: p50 {} p99 {} p999 {} max {} n {}", p.p50, p.p99, p.p999, p.max, p.count);
    }
    for t in TransportKind::ALL {
        for w in [WaitArg::Spin, WaitArg::Predict, WaitArg::Blocking] {
            let log = dir.join(format!("pp-{t}-{w:?}.hlog"));
            let pong = base(PeerRole::Pong, t, w, 1, None);
            let ping = base(PeerRole::Ping, t, w, 0, Some(log.clone()));
            let h = std::thread::spawn(move || fuzzloop_tools::bench::run_peer(&pong).unwrap());
            fuzzloop_tools::bench::run_peer(&ping).unwrap();
            h.join().unwrap();
            let hs = hist::read_log(&log).unwrap();
            for k in ["one_way", "y_oneway", "v_oneway"] {
                let p = hist::percentiles(&hs[k]);
                println!("{t}-{w:?} {k}: p50 {} p90 {} p99 {} max {} n {}", p.p50, p.p90, p.p99, p.max, p.count);
            }
            println!("{}", std::fs::read_to_string(log.with_extension("json")).unwrap().replace('\n', " "));
        }
    }
}
