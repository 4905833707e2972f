//! Both ends of the handshake (PROTOCOL.md, section 3), written once for both daemons.
//!
//! - [`plant_side`]: publish the [`PlantDescriptor`], re-publish it every
//!   `DESCRIPTOR_RESEND_PERIOD_MS` until a controller answers, then open the data channel
//!   (`open_data`: `plant-output`) and wait (at most [`CONNECT_LIMIT`]) until the controller's
//!   output subscriber is connected so that sample 0 is not lost.
//! - [`controller_side`]: wait up to `--plant-timeout` for a descriptor, check it against what
//!   the config expects ([`check_descriptor`]: version, outputs, inputs, period, consistency),
//!   open the data channel if it accepts, and answer with a [`ControllerHello`] that accepts or
//!   refuses it.
//!
//! The transports open only the handshake channels before this (PROTOCOL.md §3, "handshake
//! services first"): a peer of another protocol version is refused here with one line on both
//! sides, before either side meets a payload type it cannot open.
//!
//! Both poll every millisecond, stop on SIGINT/SIGTERM, and say on stderr every 5 s what they
//! wait for.

use std::time::Duration;

use fuzzloop_protocol::handshake::{self, Expected, Mismatch, check_descriptor};
use fuzzloop_protocol::services::DESCRIPTOR_RESEND_PERIOD_MS;
use fuzzloop_protocol::{ControllerHello, PlantDescriptor};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::{ControllerTransport, PlantTransport, TransportError};

/// How long the plant waits, after an accepting hello, for the controller's output subscriber
/// (made before the hello, PROTOCOL.md section 3: normally already there).
pub const CONNECT_LIMIT: Duration = Duration::from_secs(2);

/// How often a waiting side says what it waits for.
const NOTE_EVERY_NS: u64 = 5_000_000_000;

/// How the plant's side ended.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantEnd {
    /// A controller accepted the descriptor, and its output subscriber is connected.
    Accepted(ControllerHello),
    /// A controller refused it; the loop does not start.
    Refused(Mismatch),
    /// No controller answered within the plant's `--controller-timeout`.
    TimedOut,
    /// SIGINT/SIGTERM before a controller answered.
    Stopped,
}

/// The plant's side (see the module docs).
pub fn plant_side<T: PlantTransport>(
    t: &mut T,
    d: &PlantDescriptor,
    stop: &Shutdown,
    loop_name: &str,
    limit: Duration,
) -> Result<PlantEnd, TransportError> {
    let resend_ns = DESCRIPTOR_RESEND_PERIOD_MS * 1_000_000;
    let limit_ns = fuzzloop_rt::clock::duration_ns(limit);
    t.publish_descriptor(d)?;
    let started = monotonic_ns();
    let mut last_resend = started;
    let mut last_note = started;
    let hello = 'wait: loop {
        if stop.requested() {
            return Ok(PlantEnd::Stopped);
        }
        while let Some(h) = t.receive_hello()? {
            if h.accepts(d.run_id) {
                break 'wait h;
            }
            if let Some(m) = Mismatch::from_hello(&h, d) {
                return Ok(PlantEnd::Refused(m));
            }
            // A hello for another run (an old plant's): not ours.
        }
        t.refresh()?;
        let now = monotonic_ns();
        if now - started >= limit_ns {
            return Ok(PlantEnd::TimedOut);
        }
        if now - last_resend >= resend_ns {
            t.publish_descriptor(d)?;
            last_resend = now;
        }
        if now - last_note >= NOTE_EVERY_NS {
            eprintln!(
                "plant-daemon: waiting for a controller on loop `{loop_name}` ({} s of {})",
                (now - started) / 1_000_000_000,
                fuzzloop_rt::duration::format_duration(limit)
            );
            last_note = now;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    // Only now the version is known to match: open `plant-output` (PROTOCOL.md §3). The
    // controller created its subscriber before answering; make sure we see it, within a
    // bound: a controller that answered and then stopped (or a foreign one that never made
    // the subscriber) must not hold the plant here without a word (issue 14).
    t.open_data()?;
    let accepted = monotonic_ns();
    while !t.controller_connected()? {
        if stop.requested() {
            return Ok(PlantEnd::Stopped);
        }
        if monotonic_ns() - accepted >= fuzzloop_rt::clock::duration_ns(CONNECT_LIMIT) {
            return Err(TransportError::Setup {
                what: "the loop with the controller".into(),
                reason: format!(
                    "controller {:#018x} accepted the descriptor, but no subscriber of its \
                     plant-output connected within {}: it stopped right after its hello, or it \
                     does not follow PROTOCOL.md section 3 (the subscriber before the hello)",
                    hello.controller_id,
                    fuzzloop_rt::duration::format_duration(CONNECT_LIMIT)
                ),
            });
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok(PlantEnd::Accepted(hello))
}

/// How the controller's side ended.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerEnd {
    /// The descriptor matches; the accepting hello was sent.
    Accepted(PlantDescriptor, ControllerHello),
    /// It does not; the refusing hello was sent. The loop does not start.
    Refused(PlantDescriptor, Mismatch),
    /// No plant announced itself within the timeout.
    TimedOut,
    /// SIGINT/SIGTERM while waiting.
    Stopped,
}

/// The controller's side (see the module docs).
pub fn controller_side<T: ControllerTransport>(
    t: &mut T,
    expected: &Expected,
    controller_id: u64,
    timeout: Duration,
    stop: &Shutdown,
    loop_name: &str,
) -> Result<ControllerEnd, TransportError> {
    let started = monotonic_ns();
    let timeout_ns = fuzzloop_rt::clock::duration_ns(timeout);
    let mut last_note = started;
    let d = loop {
        if stop.requested() {
            return Ok(ControllerEnd::Stopped);
        }
        if let Some(d) = t.receive_descriptor()? {
            break d;
        }
        let now = monotonic_ns();
        if now - started >= timeout_ns {
            return Ok(ControllerEnd::TimedOut);
        }
        if now - last_note >= NOTE_EVERY_NS {
            eprintln!(
                "controller-daemon: waiting for a plant on loop `{loop_name}` ({} s of {})",
                (now - started) / 1_000_000_000,
                fuzzloop_rt::duration::format_duration(timeout)
            );
            last_note = now;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let result = check_descriptor(&d, expected);
    if result.is_ok() {
        // Accepted: open `plant-output` and subscribe before the hello, so that the plant's
        // first sample finds the subscriber. A refused plant (another version) never meets it.
        t.open_data()?;
    }
    let hello = handshake::hello(&d, expected, controller_id, &result);
    t.publish_hello(&hello)?;
    Ok(match result {
        Ok(()) => ControllerEnd::Accepted(d, hello),
        Err(m) => ControllerEnd::Refused(d, m),
    })
}
