//! The controller's side of the handshake (issue 5): wait up to `--plant-timeout` for a plant's
//! [`PlantDescriptor`], check it against the config ([`check_descriptor`]: version, outputs,
//! inputs, period, consistency), answer with a [`ControllerHello`] that accepts or refuses it.

use std::time::Duration;

use fuzzloop_protocol::handshake::{self, Expected, Mismatch, check_descriptor};
use fuzzloop_protocol::{ControllerHello, PlantDescriptor};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::{ControllerTransport, TransportError};

/// How the handshake ended.
#[derive(Debug, Clone, PartialEq)]
pub enum HandshakeEnd {
    /// The descriptor matches; the accepting hello was sent.
    Accepted(PlantDescriptor, ControllerHello),
    /// It does not; the refusing hello was sent. The loop does not start.
    Refused(PlantDescriptor, Mismatch),
    /// No plant announced itself within the timeout.
    TimedOut,
    /// SIGINT/SIGTERM while waiting.
    Stopped,
}

/// Waits for a descriptor (polling every millisecond, a note on stderr every 5 s), checks it,
/// and publishes the answer.
pub fn run<T: ControllerTransport>(
    t: &mut T,
    expected: &Expected,
    controller_id: u64,
    timeout: Duration,
    stop: &Shutdown,
    loop_name: &str,
) -> Result<HandshakeEnd, TransportError> {
    let started = monotonic_ns();
    let timeout_ns = fuzzloop_rt::clock::duration_ns(timeout);
    let mut last_note = started;
    let d = loop {
        if stop.requested() {
            return Ok(HandshakeEnd::Stopped);
        }
        if let Some(d) = t.receive_descriptor()? {
            break d;
        }
        let now = monotonic_ns();
        if now - started >= timeout_ns {
            return Ok(HandshakeEnd::TimedOut);
        }
        if now - last_note >= 5_000_000_000 {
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
    let hello = handshake::hello(&d, expected, controller_id, &result);
    t.publish_hello(&hello)?;
    Ok(match result {
        Ok(()) => HandshakeEnd::Accepted(d, hello),
        Err(m) => HandshakeEnd::Refused(d, m),
    })
}
