//! The payload sweep (issue 16): the one-way time of one message of 64 B … 4 MiB over iceoryx2
//! zero-copy, a Unix stream socket and UDP, side by side in one run, beside the machine's own
//! copy of the same bytes (`memcpy`).
//!
//! Each transport moves the bytes the way a user of it would:
//!
//! - **iceoryx2**: a `[u8]` publish-subscribe service sized for the payload. The sender loans a
//!   sample, writes the payload into it, stamps it and sends it (a pointer moves); the receiver
//!   reads the sample's last byte in place, in shared memory.
//! - **uds**: a `SOCK_STREAM` socket pair (datagrams stop at the socket buffer, ~208 KiB here).
//!   The sender writes its buffer; the receiver has read every byte into its own buffer.
//! - **udp**: a pair of connected sockets on 127.0.0.1, one datagram per message, up to the
//!   datagram's limit ([`UDP_MAX`]); larger sizes are reported as not applicable, not omitted.
//!
//! The one-way time runs from the payload complete in the sender's memory (written, all but its
//! 8-byte stamp) to the receiver having read its last byte, both read on the shared
//! `CLOCK_MONOTONIC`. The two ends are two threads of one process, pinned to the loop's two cores,
//! both spinning (the hot floor's wait); each message is answered by an 8-byte acknowledgement
//! that carries the receiver's stamp, so one message is in flight at a time. The sockets are
//! non-blocking and both ends spin on them as the iceoryx2 ends spin on `receive`.
//!
//! Nothing in the measured loops allocates: buffers, samples' segments and histograms are sized
//! before the first message.

use std::collections::BTreeMap;
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::Barrier;
use std::sync::atomic::{AtomicBool, Ordering};

use fuzzloop_rt::clock::{Clock, MonotonicClock};
use fuzzloop_rt::latency::Percentiles;
use fuzzloop_transport::iox::{Iceoryx2Options, Svc};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use serde::Serialize;

use crate::error::ToolError;

/// The sizes swept, bytes: 64 B, 4 KiB, 64 KiB, 1 MiB, 4 MiB.
pub const SIZES: [usize; 5] = [64, 4 << 10, 64 << 10, 1 << 20, 4 << 20];
/// The transports swept, as bench.json's keys.
pub const TRANSPORTS: [&str; 3] = ["iceoryx2", "uds", "udp"];
/// The largest UDP payload over IPv4: 65535 − 8 (UDP header) − 20 (IP header).
pub const UDP_MAX: usize = 65_507;
/// How long one end waits for the other's next message before the message counts as lost.
const TIMEOUT_NS: u64 = 1_000_000_000;
/// The header every message starts with: `seq` (u64 LE) and the sender's stamp (u64 LE, ns).
const HEADER: usize = 16;

/// One size of one transport in `payload_sweep`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PayloadPoint {
    /// Payload complete in the sender's memory → its last byte read by the receiver (ns);
    /// `null` where the transport cannot carry the size.
    pub one_way: Option<Percentiles>,
    /// Addition: messages that got no acknowledgement within 1 s.
    pub lost: u64,
    /// Addition: why the size was not measured (`udp` beyond [`UDP_MAX`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_applicable: Option<String>,
}

/// `payload_sweep` of bench.json: transport → size in bytes (as a string) → point.
pub type PayloadSweep = BTreeMap<String, BTreeMap<String, PayloadPoint>>;

/// The machine's own copy of each size on one core (`payload_memcpy` of bench.json): what any
/// transport that copies the payload pays at least once.
pub type MemcpyFloor = BTreeMap<String, Percentiles>;

/// The sweep's settings.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// Sender's core, receiver's core.
    pub cores: [usize; 2],
    /// The sizes, bytes.
    pub sizes: Vec<usize>,
    /// The transports ([`TRANSPORTS`]' names).
    pub transports: Vec<String>,
    /// Recorded messages per size.
    pub n: u64,
    /// Unrecorded messages before them.
    pub warmup: u64,
}

impl SweepPlan {
    /// Messages per size: `n` for sizes up to 64 KiB, fewer beyond (a 4 MiB message over a
    /// socket takes milliseconds), never fewer than 10.
    pub fn n_for(&self, size: usize) -> u64 {
        let n = match size {
            s if s <= 64 << 10 => self.n,
            s if s <= 1 << 20 => self.n / 2,
            _ => self.n / 5,
        };
        n.max(10)
    }

    /// A rough upper bound of the sweep's length, seconds.
    pub fn estimate_s(&self) -> f64 {
        let mut s = 0.0;
        for &size in &self.sizes {
            let per = 2e-6 + size as f64 * 1.5e-9;
            s += self.transports.len() as f64
                * ((self.n_for(size) + self.warmup) as f64 * per + 0.05);
        }
        s
    }
}

/// `size` as bench.json's key: the bytes in decimal (`"1048576"`).
pub fn key(size: usize) -> String {
    size.to_string()
}

/// A histogram of 1 ns … 100 s at 3 significant digits, allocated once: recording into it
/// never allocates.
fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds")
}

/// The byte every payload of message `seq` is filled with.
fn fill_byte(seq: u64) -> u8 {
    (seq as u8) ^ 0x5a
}

fn err(what: &str, e: impl std::fmt::Display) -> ToolError {
    ToolError::Daemon(format!("bench payload sweep: {what}: {e}"))
}

/// Runs the sweep: every transport at every size, in that order (a size's transports one after
/// the other, so that a drift of the machine hits them alike).
pub fn run(plan: &SweepPlan) -> Result<(PayloadSweep, MemcpyFloor), ToolError> {
    let mut sweep: PayloadSweep = BTreeMap::new();
    let mut memcpy = BTreeMap::new();
    for &size in &plan.sizes {
        let n = plan.n_for(size);
        memcpy.insert(
            key(size),
            memcpy_floor(size, n, plan.warmup, plan.cores[0])?,
        );
        for t in &plan.transports {
            let point = match t.as_str() {
                "udp" if size > UDP_MAX => PayloadPoint {
                    one_way: None,
                    lost: 0,
                    not_applicable: Some(format!(
                        "a UDP datagram carries at most {UDP_MAX} B over IPv4"
                    )),
                },
                "iceoryx2" | "uds" | "udp" => measure(t, size, n, plan.warmup, plan.cores)?,
                other => return Err(err("transport", format!("unknown `{other}`"))),
            };
            sweep.entry(t.clone()).or_default().insert(key(size), point);
        }
    }
    Ok((sweep, memcpy))
}

/// The one-core copy of `size` bytes from one buffer into another, `n` times after `warmup`.
fn memcpy_floor(size: usize, n: u64, warmup: u64, core: usize) -> Result<Percentiles, ToolError> {
    let clock = MonotonicClock;
    std::thread::scope(|s| {
        s.spawn(|| {
            let _ = fuzzloop_rt::affinity::pin_to_core(core);
            let mut a = vec![0u8; size];
            let mut b = vec![0u8; size];
            let mut h = new_hist();
            for k in 0..warmup + n {
                a.fill(fill_byte(k));
                let t0 = clock.now_ns();
                b.copy_from_slice(&a);
                let last = std::hint::black_box(b[size - 1]);
                let t1 = clock.now_ns();
                debug_assert_eq!(last, fill_byte(k));
                if k >= warmup {
                    let _ = h.record((t1 - t0).max(1));
                }
            }
            Percentiles::from_histogram(&h)
        })
        .join()
        .map_err(|_| err("memcpy", "the thread panicked"))
    })
}

/// The sending end of one transport: fills, stamps and sends message `seq`, and waits for its
/// acknowledgement (the receiver's stamp).
trait Sender {
    /// Writes the payload of `seq` (all but the stamp) into the transport's buffer or sample,
    /// then the stamp `now()` and sends it; returns the stamp.
    fn send(&mut self, seq: u64, clock: &MonotonicClock) -> Result<u64, ToolError>;
    /// The receiver's stamp for the last message, or `None` after [`TIMEOUT_NS`].
    fn ack(&mut self, clock: &MonotonicClock) -> Result<Option<u64>, ToolError>;
}

/// The receiving end: waits for the next message, reads it to its last byte, stamps, answers.
trait Receiver {
    /// Spins until a whole message has been read (its last byte included), then answers with the
    /// stamp taken right after. `false`: `stop` was set.
    fn serve_one(&mut self, clock: &MonotonicClock, stop: &AtomicBool) -> Result<bool, ToolError>;
}

/// Measures one transport at one size.
fn measure(
    transport: &str,
    size: usize,
    n: u64,
    warmup: u64,
    cores: [usize; 2],
) -> Result<PayloadPoint, ToolError> {
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(Barrier::new(2));
    let name = format!(
        "b{}-payload-{transport}-{size}-{}",
        std::process::id(),
        fuzzloop_rt::process::random_u64() % 1_000_000
    );
    // Each end is built in its own thread (iceoryx2's ports stay in the thread that made them).
    let (uds_a, uds_b) = if transport == "uds" {
        let (a, b) = UnixStream::pair().map_err(|e| err("socketpair", e))?;
        (Some(a), Some(b))
    } else {
        (None, None)
    };
    let (udp_a, udp_b) = if transport == "udp" {
        let a = std::net::UdpSocket::bind("127.0.0.1:0").map_err(|e| err("udp bind", e))?;
        let b = std::net::UdpSocket::bind("127.0.0.1:0").map_err(|e| err("udp bind", e))?;
        a.connect(b.local_addr().map_err(|e| err("udp", e))?)
            .map_err(|e| err("udp connect", e))?;
        b.connect(a.local_addr().map_err(|e| err("udp", e))?)
            .map_err(|e| err("udp connect", e))?;
        (Some(a), Some(b))
    } else {
        (None, None)
    };
    let transport = transport.to_string();
    let rx = {
        let (stop, ready, name, transport) =
            (stop.clone(), ready.clone(), name.clone(), transport.clone());
        std::thread::spawn(move || -> Result<(), ToolError> {
            let _ = fuzzloop_rt::affinity::pin_to_core(cores[1]);
            let built: Result<Box<dyn Receiver>, ToolError> = match transport.as_str() {
                "iceoryx2" => IoxEnd::new(&name, size, false).map(|e| Box::new(e) as _),
                "uds" => {
                    SockEnd::stream(uds_b.expect("made above"), size).map(|e| Box::new(e) as _)
                }
                _ => SockEnd::udp(udp_b.expect("made above"), size).map(|e| Box::new(e) as _),
            };
            ready.wait();
            let mut end = built?;
            ready.wait();
            let clock = MonotonicClock;
            while end.serve_one(&clock, &stop)? {}
            Ok(())
        })
    };
    // The sender in a thread of its own too: pinning is per thread, the caller stays unpinned.
    let tx = {
        let (ready, name, transport) = (ready.clone(), name.clone(), transport.clone());
        std::thread::spawn(move || -> Result<PayloadPoint, ToolError> {
            let _ = fuzzloop_rt::affinity::pin_to_core(cores[0]);
            let built: Result<Box<dyn Sender>, ToolError> = match transport.as_str() {
                "iceoryx2" => IoxEnd::new(&name, size, true).map(|e| Box::new(e) as _),
                "uds" => {
                    SockEnd::stream(uds_a.expect("made above"), size).map(|e| Box::new(e) as _)
                }
                _ => SockEnd::udp(udp_a.expect("made above"), size).map(|e| Box::new(e) as _),
            };
            ready.wait();
            let mut end = built?;
            ready.wait();
            let clock = MonotonicClock;
            let mut h = new_hist();
            let mut lost = 0;
            for seq in 0..warmup + n {
                let t0 = end.send(seq, &clock)?;
                match end.ack(&clock)? {
                    Some(t1) if seq >= warmup => {
                        let _ = h.record(t1.saturating_sub(t0).max(1));
                    }
                    Some(_) => {}
                    None if seq >= warmup => lost += 1,
                    None => {}
                }
            }
            Ok(PayloadPoint {
                one_way: Some(Percentiles::from_histogram(&h)),
                lost,
                not_applicable: None,
            })
        })
    };
    let tx_result = tx
        .join()
        .map_err(|_| err(&transport, "the sending thread panicked"));
    stop.store(true, Ordering::Relaxed);
    let rx_result = rx
        .join()
        .map_err(|_| err(&transport, "the receiving thread panicked"))?;
    let point = tx_result??;
    rx_result?;
    Ok(point)
}

/// One end of the iceoryx2 pair: `<name>/data` (`[u8]`, sized for the payload) one way and
/// `<name>/ack` (`u64`) back.
struct IoxEnd {
    _node: Node<Svc>,
    data_pub: Option<iceoryx2::port::publisher::Publisher<Svc, [u8], ()>>,
    data_sub: Option<iceoryx2::port::subscriber::Subscriber<Svc, [u8], ()>>,
    ack_pub: Option<iceoryx2::port::publisher::Publisher<Svc, u64, ()>>,
    ack_sub: Option<iceoryx2::port::subscriber::Subscriber<Svc, u64, ()>>,
    size: usize,
    expect: u64,
}

impl IoxEnd {
    fn new(name: &str, size: usize, sender: bool) -> Result<Self, ToolError> {
        let opts = Iceoryx2Options::from_env(name);
        let node = opts
            .create_node(if sender { "payload-tx" } else { "payload-rx" })
            .map_err(|e| err("iceoryx2 node", e))?;
        let sname = |s: &str| -> Result<ServiceName, ToolError> {
            ServiceName::new(&format!("fuzzloop-bench/{name}/{s}"))
                .map_err(|e| err("iceoryx2 service name", format!("{e:?}")))
        };
        let open = |what: &str, e: &dyn std::fmt::Debug| err(what, format!("{e:?}"));
        let data = retry(|| {
            node.service_builder(&sname("data")?)
                .publish_subscribe::<[u8]>()
                .max_publishers(1)
                .max_subscribers(1)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .open_or_create()
                .map_err(|e| open("iceoryx2 data service", &e))
        })?;
        let ack = retry(|| {
            node.service_builder(&sname("ack")?)
                .publish_subscribe::<u64>()
                .max_publishers(1)
                .max_subscribers(1)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .open_or_create()
                .map_err(|e| open("iceoryx2 ack service", &e))
        })?;
        let mut end = IoxEnd {
            _node: node,
            data_pub: None,
            data_sub: None,
            ack_pub: None,
            ack_sub: None,
            size,
            expect: 0,
        };
        if sender {
            end.data_pub = Some(
                data.publisher_builder()
                    .initial_max_slice_len(size)
                    .max_loaned_samples(1)
                    .create()
                    .map_err(|e| open("iceoryx2 publisher", &e))?,
            );
            end.ack_sub = Some(
                ack.subscriber_builder()
                    .create()
                    .map_err(|e| open("iceoryx2 subscriber", &e))?,
            );
        } else {
            end.data_sub = Some(
                data.subscriber_builder()
                    .create()
                    .map_err(|e| open("iceoryx2 subscriber", &e))?,
            );
            end.ack_pub = Some(
                ack.publisher_builder()
                    .create()
                    .map_err(|e| open("iceoryx2 publisher", &e))?,
            );
        }
        Ok(end)
    }
}

/// Tries `f` a few times: the two ends create the same services at once.
fn retry<V>(mut f: impl FnMut() -> Result<V, ToolError>) -> Result<V, ToolError> {
    let mut last = None;
    for _ in 0..20 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => last = Some(e),
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    Err(last.expect("tried at least once"))
}

impl Sender for IoxEnd {
    fn send(&mut self, seq: u64, clock: &MonotonicClock) -> Result<u64, ToolError> {
        let p = self.data_pub.as_ref().expect("a sender");
        let b = fill_byte(seq);
        let sample = p
            .loan_slice_uninit(self.size)
            .map_err(|e| err("iceoryx2 loan", format!("{e:?}")))?;
        let mut sample = sample.write_from_fn(|_| b);
        let payload = sample.payload_mut();
        payload[..8].copy_from_slice(&seq.to_le_bytes());
        let t0 = clock.now_ns();
        payload[8..HEADER].copy_from_slice(&t0.to_le_bytes());
        sample
            .send()
            .map_err(|e| err("iceoryx2 send", format!("{e:?}")))?;
        self.expect = seq;
        Ok(t0)
    }

    fn ack(&mut self, clock: &MonotonicClock) -> Result<Option<u64>, ToolError> {
        let s = self.ack_sub.as_ref().expect("a sender");
        let until = clock.now_ns() + TIMEOUT_NS;
        loop {
            if let Some(a) = s
                .receive()
                .map_err(|e| err("iceoryx2 receive", format!("{e:?}")))?
            {
                return Ok(Some(*a));
            }
            if clock.now_ns() > until {
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }
}

impl Receiver for IoxEnd {
    fn serve_one(&mut self, clock: &MonotonicClock, stop: &AtomicBool) -> Result<bool, ToolError> {
        let s = self.data_sub.as_ref().expect("a receiver");
        loop {
            if let Some(sample) = s
                .receive()
                .map_err(|e| err("iceoryx2 receive", format!("{e:?}")))?
            {
                let p = sample.payload();
                // The last byte, read in place in shared memory.
                let last = std::hint::black_box(p[p.len() - 1]);
                let t1 = clock.now_ns();
                let seq = u64::from_le_bytes(p[..8].try_into().expect("8 bytes"));
                check(seq, last, p.len(), self.size, self.expect)?;
                self.expect = seq + 1;
                drop(sample);
                self.ack_pub
                    .as_ref()
                    .expect("a receiver")
                    .send_copy(t1)
                    .map_err(|e| err("iceoryx2 send", format!("{e:?}")))?;
                return Ok(true);
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            std::hint::spin_loop();
        }
    }
}

/// A received message is the one expected: its size and last byte match its `seq`.
fn check(seq: u64, last: u8, len: usize, size: usize, expect: u64) -> Result<(), ToolError> {
    if len != size || last != fill_byte(seq) || seq < expect {
        return Err(err(
            "receive",
            format!(
                "message {seq} of {len} B ending in {last:#x}, expected {size} B ending in {:#x} \
                 (message {expect} or later)",
                fill_byte(seq)
            ),
        ));
    }
    Ok(())
}

/// A non-blocking socket end (a Unix stream, or a connected UDP socket) with its buffer.
struct SockEnd {
    sock: Sock,
    buf: Vec<u8>,
    size: usize,
    expect: u64,
}

enum Sock {
    Stream(UnixStream),
    Udp(std::net::UdpSocket),
}

impl SockEnd {
    fn stream(s: UnixStream, size: usize) -> Result<Self, ToolError> {
        s.set_nonblocking(true)
            .map_err(|e| err("uds nonblocking", e))?;
        Ok(SockEnd {
            sock: Sock::Stream(s),
            buf: vec![0; size.max(HEADER)],
            size,
            expect: 0,
        })
    }

    fn udp(s: std::net::UdpSocket, size: usize) -> Result<Self, ToolError> {
        s.set_nonblocking(true)
            .map_err(|e| err("udp nonblocking", e))?;
        Ok(SockEnd {
            sock: Sock::Udp(s),
            // One byte more than the message: a longer datagram would show as a wrong length.
            buf: vec![0; size.max(HEADER) + 1],
            size,
            expect: 0,
        })
    }

    /// Writes `buf[..len]` whole, spinning on a full socket buffer.
    fn write_all(&mut self, len: usize, clock: &MonotonicClock) -> Result<(), ToolError> {
        let until = clock.now_ns() + TIMEOUT_NS;
        match &mut self.sock {
            Sock::Stream(s) => {
                let mut off = 0;
                while off < len {
                    match s.write(&self.buf[off..len]) {
                        Ok(k) => off += k,
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            if clock.now_ns() > until {
                                return Err(err("uds write", "the socket stayed full for 1 s"));
                            }
                            std::hint::spin_loop();
                        }
                        Err(e) if e.kind() == ErrorKind::Interrupted => {}
                        Err(e) => return Err(err("uds write", e)),
                    }
                }
                Ok(())
            }
            Sock::Udp(s) => loop {
                match s.send(&self.buf[..len]) {
                    Ok(k) if k == len => return Ok(()),
                    Ok(k) => return Err(err("udp send", format!("sent {k} of {len} B"))),
                    Err(e)
                        if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) =>
                    {
                        if clock.now_ns() > until {
                            return Err(err("udp send", "the socket stayed full for 1 s"));
                        }
                        std::hint::spin_loop();
                    }
                    Err(e) => return Err(err("udp send", e)),
                }
            },
        }
    }

    /// Reads one message of `len` bytes into `buf[..len]`, spinning; `None` when `give_up` says
    /// so before any byte came, or the peer closed the stream there.
    fn read_msg(
        &mut self,
        len: usize,
        mut give_up: impl FnMut() -> bool,
    ) -> Result<Option<()>, ToolError> {
        match &mut self.sock {
            Sock::Stream(s) => {
                let mut off = 0;
                while off < len {
                    match s.read(&mut self.buf[off..len]) {
                        // The peer closed between two messages: it is done.
                        Ok(0) if off == 0 => return Ok(None),
                        Ok(0) => return Err(err("uds read", "the peer closed mid-message")),
                        Ok(k) => off += k,
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            if off == 0 && give_up() {
                                return Ok(None);
                            }
                            std::hint::spin_loop();
                        }
                        Err(e) if e.kind() == ErrorKind::Interrupted => {}
                        Err(e) => return Err(err("uds read", e)),
                    }
                }
                Ok(Some(()))
            }
            Sock::Udp(s) => loop {
                match s.recv(&mut self.buf) {
                    Ok(k) if k == len => return Ok(Some(())),
                    Ok(k) => return Err(err("udp recv", format!("{k} B, expected {len} B"))),
                    Err(e)
                        if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) =>
                    {
                        if give_up() {
                            return Ok(None);
                        }
                        std::hint::spin_loop();
                    }
                    Err(e) => return Err(err("udp recv", e)),
                }
            },
        }
    }
}

impl Sender for SockEnd {
    fn send(&mut self, seq: u64, clock: &MonotonicClock) -> Result<u64, ToolError> {
        let size = self.size;
        self.buf[..size].fill(fill_byte(seq));
        self.buf[..8].copy_from_slice(&seq.to_le_bytes());
        let t0 = clock.now_ns();
        self.buf[8..HEADER].copy_from_slice(&t0.to_le_bytes());
        self.write_all(size, clock)?;
        Ok(t0)
    }

    fn ack(&mut self, clock: &MonotonicClock) -> Result<Option<u64>, ToolError> {
        let until = clock.now_ns() + TIMEOUT_NS;
        let got = self.read_msg(8, || clock.now_ns() > until)?;
        Ok(got.map(|()| u64::from_le_bytes(self.buf[..8].try_into().expect("8 bytes"))))
    }
}

impl Receiver for SockEnd {
    fn serve_one(&mut self, clock: &MonotonicClock, stop: &AtomicBool) -> Result<bool, ToolError> {
        let size = self.size;
        if self
            .read_msg(size, || stop.load(Ordering::Relaxed))?
            .is_none()
        {
            return Ok(false);
        }
        // Every byte is in this end's buffer; the last one is read from there.
        let last = std::hint::black_box(self.buf[size - 1]);
        let t1 = clock.now_ns();
        let seq = u64::from_le_bytes(self.buf[..8].try_into().expect("8 bytes"));
        check(seq, last, size, size, self.expect)?;
        self.expect = seq + 1;
        self.buf[..8].copy_from_slice(&t1.to_le_bytes());
        self.write_all(8, clock)?;
        Ok(true)
    }
}

/// The crossover of two transports: the smallest size from which `a`'s one-way p50 stays below
/// `b`'s at every larger size measured (`None`: never, or nothing to compare).
pub fn crossover(sweep: &PayloadSweep, a: &str, b: &str) -> Option<usize> {
    let (ta, tb) = (sweep.get(a)?, sweep.get(b)?);
    let mut sizes: Vec<usize> = ta.keys().filter_map(|k| k.parse().ok()).collect();
    sizes.sort_unstable();
    let below = |s: usize| -> Option<bool> {
        let pa = ta.get(&key(s))?.one_way.as_ref()?.p50;
        let pb = tb.get(&key(s))?.one_way.as_ref()?.p50;
        Some(pa < pb)
    };
    let mut from = None;
    for &s in sizes.iter().rev() {
        match below(s) {
            Some(true) => from = Some(s),
            Some(false) => break,
            None => {}
        }
    }
    from
}

/// `b`'s one-way p50 over `a`'s at `size` (how many times faster `a` is).
pub fn ratio_p50(sweep: &PayloadSweep, a: &str, b: &str, size: usize) -> Option<f64> {
    let pa = sweep.get(a)?.get(&key(size))?.one_way.as_ref()?.p50;
    let pb = sweep.get(b)?.get(&key(size))?.one_way.as_ref()?.p50;
    (pa > 0).then(|| pb as f64 / pa as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_size_is_measured_for_iceoryx2_and_uds_and_udp_says_where_it_stops() {
        let cores = fuzzloop_rt::affinity::available_cores();
        let cores = [
            cores.first().copied().unwrap_or(0),
            cores.get(1).copied().unwrap_or(0),
        ];
        let plan = SweepPlan {
            cores,
            sizes: SIZES.to_vec(),
            transports: TRANSPORTS.iter().map(|s| s.to_string()).collect(),
            n: 10,
            warmup: 2,
        };
        let (sweep, memcpy) = run(&plan).unwrap();
        for size in SIZES {
            let k = key(size);
            assert!(memcpy[&k].count >= 10);
            for t in ["iceoryx2", "uds"] {
                let p = &sweep[t][&k];
                let ow = p.one_way.as_ref().unwrap_or_else(|| panic!("{t} {k}"));
                assert_eq!(ow.count + p.lost, plan.n_for(size), "{t} {k}");
                assert!(ow.count > 0 && ow.p50 > 0, "{t} {k}");
                assert!(p.not_applicable.is_none());
            }
            let u = &sweep["udp"][&k];
            assert_eq!(u.one_way.is_some(), size <= UDP_MAX, "udp {k}");
            assert_eq!(u.not_applicable.is_some(), size > UDP_MAX, "udp {k}");
        }
        assert!(sweep["iceoryx2"].contains_key("1048576"));
        let json = serde_json::to_value(&sweep).unwrap();
        assert!(json["udp"]["4194304"]["one_way"].is_null());
        assert!(json["uds"]["4194304"]["one_way"]["p50"].as_u64().unwrap() > 0);
    }

    #[test]
    fn the_crossover_is_where_a_stays_below_b_for_good() {
        let pt = |p50: u64| PayloadPoint {
            one_way: Some(Percentiles {
                p50,
                ..Default::default()
            }),
            lost: 0,
            not_applicable: None,
        };
        let mut s: PayloadSweep = BTreeMap::new();
        for (t, v) in [("a", [5, 9, 3, 2]), ("b", [6, 4, 4, 8])] {
            for (size, p) in [1usize, 2, 3, 4].iter().zip(v) {
                s.entry(t.into()).or_default().insert(key(*size), pt(p));
            }
        }
        assert_eq!(crossover(&s, "a", "b"), Some(3));
        assert_eq!(crossover(&s, "b", "a"), None);
        assert_eq!(ratio_p50(&s, "a", "b", 4), Some(4.0));
        assert_eq!(ratio_p50(&s, "a", "c", 4), None);
    }
}
