//! What a sleep costs the next publish: times `loan_uninit`, `write_payload` + `send`, `notify`
//! and `receive` of one iceoryx2 sample per millisecond, with the thread spinning between samples
//! (warm) or sleeping 0.9 ms of each (cold, as a `predict` daemon does). On this 2-vCPU VM the cold
//! loan costs ~4 µs against ~0.6 µs warm, which is why the transport loans its next slot in the
//! node's idle time (`idle`), and why the controller warms its step up after each sleep.
//!
//!     cargo run -p fuzzloop-transport --example cold_probe            # warm
//!     cargo run -p fuzzloop-transport --example cold_probe -- sleep   # cold
//!
//! Files go to the iceoryx2 prefix `fzlcold_` (remove `/dev/shm/fzlcold_*` afterwards).
use fuzzloop_rt::clock::monotonic_ns;
use iceoryx2::prelude::*;

fn main() {
    fuzzloop_rt::affinity::pin_to_core(0).unwrap();
    let _ = fuzzloop_rt::process::set_timer_slack_ns(1);
    let mut config = iceoryx2::config::Config::default();
    config.global.prefix = FileName::new(b"fzlcold_").unwrap();
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let svc = node
        .service_builder(&ServiceName::new("cold/x").unwrap())
        .publish_subscribe::<[u64; 14]>()
        .open_or_create()
        .unwrap();
    let ev = node
        .service_builder(&ServiceName::new("cold/e").unwrap())
        .event()
        .open_or_create()
        .unwrap();
    let p = svc.publisher_builder().create().unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let n = ev.notifier_builder().create().unwrap();
    let sleep = std::env::args().any(|a| a == "sleep");
    let (mut loan, mut sendt, mut notif, mut recv) = (vec![], vec![], vec![], vec![]);
    for _ in 0..3000 {
        let t = monotonic_ns();
        if sleep {
            std::thread::sleep(std::time::Duration::from_micros(900));
        }
        while monotonic_ns() - t < 950_000 {}
        let t0 = monotonic_ns();
        let s = p.loan_uninit().unwrap();
        let t1 = monotonic_ns();
        s.write_payload([t1; 14]).send().unwrap();
        let t2 = monotonic_ns();
        n.notify().unwrap();
        let t3 = monotonic_ns();
        let _ = sub.receive().unwrap().unwrap();
        let t4 = monotonic_ns();
        loan.push(t1 - t0);
        sendt.push(t2 - t1);
        notif.push(t3 - t2);
        recv.push(t4 - t3);
    }
    for (name, v) in [
        ("loan", &mut loan),
        ("write+send", &mut sendt),
        ("notify", &mut notif),
        ("receive", &mut recv),
    ] {
        v.sort();
        println!(
            "{name}: p50 {} p90 {} p99 {}",
            v[v.len() / 2],
            v[v.len() * 9 / 10],
            v[v.len() * 99 / 100]
        );
    }
}
