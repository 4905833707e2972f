//! Scratch probe (not part of the crate's API): the cost of one iceoryx2 publish and of the
//! one-way latency between two pinned threads spinning on `receive`.

use fuzzloop_protocol::{Command, PlantOutput};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_transport::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport};

fn main() {
    let opts = Iceoryx2Options {
        loop_name: "probe".into(),
        prefix: Some("fzlprobe_".into()),
        root: None,
        listen: false,
    };
    let o2 = opts.clone();
    let c = std::thread::spawn(move || {
        fuzzloop_rt::affinity::pin_to_core(1).unwrap();
        let mut c = Iceoryx2Controller::open(&o2).unwrap();
        let mut lat = Vec::with_capacity(20000);
        let mut n = 0;
        while n < (if std::env::args().any(|a| a == "sleep") { 3000 } else { 20000 }) {
            if let Some(y) = c.receive_output().unwrap() {
                let now = monotonic_ns();
                lat.push(now - y.t_pub_ns);
                let cmd = Command { seq: y.seq, n_inputs: 1, t_pub_ns: monotonic_ns(), ..Default::default() };
                c.publish_command(&cmd).unwrap();
                c.idle().unwrap();
                n += 1;
            }
        }
        lat
    });
    fuzzloop_rt::affinity::pin_to_core(0).unwrap();
    let mut p = Iceoryx2Plant::open(&opts).unwrap();
    while !p.controller_connected().unwrap() {}
    std::thread::sleep(std::time::Duration::from_millis(50));
    let mut send = Vec::new();
    let mut back = Vec::new();
    for k in 0..(if std::env::args().any(|a| a == "sleep") { 3000 } else { 20000 }) {
        let t0 = monotonic_ns();
        p.publish_output(&PlantOutput { seq: k, t_pub_ns: t0, n_outputs: 1, ..Default::default() }).unwrap();
        send.push(monotonic_ns() - t0);
        loop {
            if let Some(c) = p.receive_command().unwrap() {
                back.push(monotonic_ns() - c.t_pub_ns);
                p.idle().unwrap();
                break;
            }
        }
        let t = monotonic_ns();
        if std::env::args().any(|a| a == "sleep") {
            std::thread::sleep(std::time::Duration::from_micros(900));
            while monotonic_ns() - t < 950_000 {}
        } else {
            while monotonic_ns() - t < 50_000 {}
        }
    }
    let mut lat = c.join().unwrap();
    for (name, v) in [("publish", &mut send), ("y one-way", &mut lat), ("v one-way", &mut back)] {
        v.sort();
        println!("{name}: p50 {} p90 {} p99 {}", v[v.len() / 2], v[v.len() * 9 / 10], v[v.len() * 99 / 100]);
    }
}
