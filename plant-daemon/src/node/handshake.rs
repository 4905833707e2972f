//! The plant's side of the handshake (issue 5): build the [`PlantDescriptor`], publish it, re-publish
//! it every `DESCRIPTOR_RESEND_PERIOD_MS` until a controller answers, and wait until the
//! controller's output subscriber is connected so that sample 0 is not lost.

use std::time::Duration;

use fuzzloop_protocol::handshake::Mismatch;
use fuzzloop_protocol::plant_to_controller::{DESCRIPTOR_FLAG_LOCKSTEP, DESCRIPTOR_FLAG_TELEMETRY};
use fuzzloop_protocol::services::DESCRIPTOR_RESEND_PERIOD_MS;
use fuzzloop_protocol::{
    ControllerHello, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PROTOCOL_VERSION, PlantDescriptor,
    encode_name,
};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_rt::config::ConfigError;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_transport::{PlantTransport, TransportError};

use crate::plant::PlantSim;

/// The descriptor of `plant` for run `run_id`. Refuses (naming `plant.model`) a plant larger than
/// the protocol's fixed sizes.
pub fn descriptor(
    plant: &PlantSim,
    run_id: u64,
    period_ns: u64,
    command_budget_ns: u64,
    watchdog_ticks: u32,
    lockstep: bool,
) -> Result<PlantDescriptor, ConfigError> {
    let n = plant.n_inputs();
    let n_states = plant.state_len();
    if n > MAX_OUTPUTS.min(MAX_INPUTS) || n_states > MAX_STATES {
        return Err(ConfigError::invalid(
            "plant.model",
            format!(
                "`{}` has {n} inputs/outputs and {n_states} states; the protocol carries at most \
                 {MAX_OUTPUTS} outputs, {MAX_INPUTS} inputs and {MAX_STATES} states",
                plant.model().name()
            ),
        ));
    }
    let name = plant.model().name();
    let mut d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        flags: DESCRIPTOR_FLAG_TELEMETRY
            | if lockstep {
                DESCRIPTOR_FLAG_LOCKSTEP
            } else {
                0
            },
        run_id,
        period_ns,
        command_budget_ns,
        n_outputs: n as u32,
        n_inputs: n as u32,
        n_states: n_states as u32,
        watchdog_ticks: if lockstep { 0 } else { watchdog_ticks },
        plant_name: encode_name(name).map_err(|e| {
            ConfigError::invalid(
                "plant.model",
                format!("the name `{name}` cannot be sent: {e}"),
            )
        })?,
        ..Default::default()
    };
    for (i, &m) in plant.orders().iter().enumerate() {
        d.state_orders[i] = m as u32;
    }
    for i in 0..n {
        // "y1".."y8" and "v1".."v8" always fit the 16-byte field.
        d.signal_names[i] = encode_name(&format!("y{}", i + 1)).unwrap_or_default();
        d.signal_names[MAX_OUTPUTS + i] = encode_name(&format!("v{}", i + 1)).unwrap_or_default();
    }
    Ok(d)
}

/// How the handshake ended.
#[derive(Debug, Clone, PartialEq)]
pub enum HandshakeEnd {
    /// A controller accepted the descriptor, and its output subscriber is connected.
    Accepted(ControllerHello),
    /// A controller refused it; the loop does not start.
    Refused(Mismatch),
    /// SIGINT/SIGTERM before a controller answered.
    Stopped,
}

/// Publishes `d`, re-publishes it every `DESCRIPTOR_RESEND_PERIOD_MS` (and lets late subscribers
/// see its history) until a hello for this run arrives, then waits for the controller's output
/// subscriber. Says on stderr what it waits for, every 5 s.
pub fn run<T: PlantTransport>(
    t: &mut T,
    d: &PlantDescriptor,
    stop: &Shutdown,
    loop_name: &str,
) -> Result<HandshakeEnd, TransportError> {
    let resend_ns = DESCRIPTOR_RESEND_PERIOD_MS * 1_000_000;
    let note_ns = 5_000_000_000;
    t.publish_descriptor(d)?;
    let started = monotonic_ns();
    let mut last_resend = started;
    let mut last_note = started;
    let hello = 'wait: loop {
        if stop.requested() {
            return Ok(HandshakeEnd::Stopped);
        }
        while let Some(h) = t.receive_hello()? {
            if h.accepts(d.run_id) {
                break 'wait h;
            }
            if let Some(m) = Mismatch::from_hello(&h, d) {
                return Ok(HandshakeEnd::Refused(m));
            }
            // A hello for another run (an old plant's): not ours.
        }
        t.refresh()?;
        let now = monotonic_ns();
        if now - last_resend >= resend_ns {
            t.publish_descriptor(d)?;
            last_resend = now;
        }
        if now - last_note >= note_ns {
            eprintln!(
                "plant-daemon: waiting for a controller on loop `{loop_name}` ({} s)",
                (now - started) / 1_000_000_000
            );
            last_note = now;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    // The controller created its subscriber before answering; make sure we see it.
    while !t.controller_connected()? {
        if stop.requested() {
            return Ok(HandshakeEnd::Stopped);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok(HandshakeEnd::Accepted(hello))
}
