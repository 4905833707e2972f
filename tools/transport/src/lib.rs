//! fuzzloop's transport seam: how the plant and the controller exchange their samples.
//!
//! The two daemons never touch a transport directly. The plant node talks to a
//! [`PlantTransport`], the controller node to a [`ControllerTransport`]; both are small traits over
//! the `#[repr(C)]` samples of `fuzzloop-protocol`:
//!
//! | direction            | sample                                    | plant side             | controller side        |
//! |----------------------|-------------------------------------------|------------------------|------------------------|
//! | plant → controller   | [`PlantDescriptor`] (handshake)           | `publish_descriptor`   | `receive_descriptor`   |
//! | controller → plant   | [`ControllerHello`] (handshake)           | `receive_hello`        | `publish_hello`        |
//! | plant → controller   | [`PlantOutput`] y_k, every tick           | `publish_output`       | `receive_output`       |
//! | controller → plant   | [`Command`] v_k, every tick               | `receive_command`      | `publish_command`      |
//! | plant → recorder     | [`Telemetry`] x_k, u_k, every tick        | `publish_telemetry`    | (never: output feedback) |
//!
//! Receiving is always a non-blocking `receive_*` (the newest queued sample or `None`) plus a
//! `block_for_*` that sleeps in the transport's own blocking primitive until something may have
//! arrived or a timeout passes. The three wait strategies of `contract.md` — `spin`, `predict` and
//! `blocking` — are written once, in [`wait`], on top of these two calls, and every transport gets
//! them through the provided [`PlantTransport::wait_command`] and
//! [`ControllerTransport::wait_output`], so the nodes do not change with the transport.
//!
//! - [`iox`] is the iceoryx2 implementation, the default: zero-copy publish-subscribe
//!   (`loan_uninit` → `write_payload` → `send`) on the services that `fuzzloop_protocol::services`
//!   names and configures, plus the two event services for the `blocking` wait.
//! - [`udp`] (127.0.0.1) and [`uds`] (Unix datagram sockets), on the shared [`socket`] framing,
//!   carry the same `#[repr(C)]` bytes: a non-blocking `recv` for `spin`/`predict`, `ppoll` with a
//!   nanosecond timeout for `blocking`. They exist so that `fuzzloop bench` can measure what
//!   people would otherwise use, side by side.
//! - [`select`] chooses one by name (`--transport iceoryx2|udp|uds`).
//!
//! The per-tick calls allocate nothing (only an error message allocates, on the error path).

use std::time::Duration;

use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};
use fuzzloop_rt::clock::Clock;

pub mod clock_sync;
pub mod domain;
pub mod iox;
pub mod select;
pub mod socket;
pub mod udp;
pub mod uds;
pub mod wait;
pub mod zenoh_link;

pub use clock_sync::PeerClock;
pub use wait::{Received, WaitPlan};

/// What a transport can tell about the peer when a watchdog trips (issue 6): dead, alive but
/// silent, or gone. iceoryx2 answers from its dead-node detection ([`iox`]); a transport that
/// cannot tell answers from [`PlantTransport::peer_present`] alone.
///
/// `Copy` and without heap data, so that a loop can keep a few of them for its report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    /// The peer's process is gone without cleaning up (killed, crashed). `cleaned`: its stale
    /// resources were removed now.
    Dead {
        /// The peer's process id, when the transport knows it.
        pid: Option<u32>,
        /// Whether its stale resources were removed.
        cleaned: bool,
    },
    /// The peer's process is alive: it is only slow, or stalled.
    Alive {
        /// The peer's process id, when the transport knows it.
        pid: Option<u32>,
    },
    /// No peer is attached any more (it left cleanly, or was never there).
    Gone,
    /// The transport cannot tell (another user's process, or no liveness information).
    Unknown,
}

impl PeerState {
    /// `dead`, `alive`, `gone` or `unknown`.
    pub fn label(&self) -> &'static str {
        match self {
            PeerState::Dead { .. } => "dead",
            PeerState::Alive { .. } => "alive",
            PeerState::Gone => "gone",
            PeerState::Unknown => "unknown",
        }
    }

    /// From [`PlantTransport::peer_present`] / [`ControllerTransport::peer_present`] alone: the
    /// answer of a transport without dead-node detection.
    pub fn from_presence(present: bool) -> Self {
        if present {
            PeerState::Alive { pid: None }
        } else {
            PeerState::Gone
        }
    }
}

impl std::fmt::Display for PeerState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let pid = |f: &mut std::fmt::Formatter<'_>, p: &Option<u32>| match p {
            Some(p) => write!(f, " (pid {p})"),
            None => Ok(()),
        };
        match self {
            PeerState::Dead { pid: p, cleaned } => {
                f.write_str("dead")?;
                pid(f, p)?;
                if *cleaned {
                    f.write_str(", its stale resources removed")?;
                }
                Ok(())
            }
            PeerState::Alive { pid: p } => {
                f.write_str("alive")?;
                pid(f, p)?;
                f.write_str(", only slow or stalled")
            }
            PeerState::Gone => f.write_str("gone (no peer attached)"),
            PeerState::Unknown => f.write_str("unknown (the transport cannot tell)"),
        }
    }
}

/// Why a transport could not be set up, or could not send or receive.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// The loop name cannot be used for service names.
    #[error("loop name: {0}")]
    LoopName(#[from] fuzzloop_protocol::LoopNameError),
    /// Something (a node, a service, a port) could not be created.
    #[error("cannot set up {what}: {reason}")]
    Setup {
        /// What was being set up (`service fuzzloop/x/command`).
        what: String,
        /// The transport's own reason.
        reason: String,
    },
    /// The place is taken: another plant (or controller) already runs on this loop.
    #[error("{what}: {reason}")]
    Busy {
        /// Who is already there.
        what: String,
        /// How to get out of it.
        reason: String,
    },
    /// A service of the loop exists with other settings than the protocol's (issue 14): a
    /// process created it first with, say, two publishers, so that a second controller could
    /// publish. Refused at open, before anything runs.
    #[error(
        "service `{service}` {setting} (PROTOCOL.md §2): another process created it with other \
         settings"
    )]
    OtherSettings {
        /// The service name (`fuzzloop/x/command`).
        service: String,
        /// What differs: `allows 2 publishers; fuzzloop needs exactly 1`.
        setting: String,
    },
    /// The iceoryx2 domain (prefix and root) is not this OS user's own (issue 14): its root, or
    /// its `global_mgmt` node counter in `/dev/shm`, belongs to another user or is writable by
    /// group or others. Refused before the node is used ([`domain`]).
    #[error("refusing the iceoryx2 domain: {path} {problem}")]
    Domain {
        /// The file or directory.
        path: String,
        /// What is wrong with it, and the way out.
        problem: String,
    },
    /// A sample could not be sent.
    #[error("cannot send {what}: {reason}")]
    Send {
        /// The sample's kind (`PlantOutput`).
        what: &'static str,
        /// The transport's reason.
        reason: String,
    },
    /// A sample could not be received.
    #[error("cannot receive {what}: {reason}")]
    Receive {
        /// The sample's kind.
        what: &'static str,
        /// The transport's reason.
        reason: String,
    },
    /// A blocking wait failed (not a timeout: a timeout is a normal return).
    #[error("cannot wait for {what}: {reason}")]
    Wait {
        /// The sample's kind.
        what: &'static str,
        /// The transport's reason.
        reason: String,
    },
}

/// The plant's end of a loop.
///
/// Methods take `&mut self` so that an implementation may keep scratch buffers (a socket
/// transport's receive buffer); none of the per-tick ones may allocate.
pub trait PlantTransport {
    /// The transport's name as `--transport` spells it (`iceoryx2`).
    fn name(&self) -> &'static str;

    /// Publishes the handshake descriptor. The plant calls it once at start and again every
    /// `DESCRIPTOR_RESEND_PERIOD_MS` until a controller accepts (the resend rule of PROTOCOL.md).
    fn publish_descriptor(&mut self, d: &PlantDescriptor) -> Result<(), TransportError>;

    /// Lets peers that connected since the last call see what they should (iceoryx2: the
    /// descriptor's history reaches a late subscriber only when the publisher updates its
    /// connections). Called while waiting for the handshake; a no-op for sockets.
    fn refresh(&mut self) -> Result<(), TransportError>;

    /// The next queued [`ControllerHello`], oldest first, if one arrived (hellos for other runs
    /// may be queued too: the plant skips them).
    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError>;

    /// Opens the data channel whose payload changes with the protocol version (iceoryx2: the
    /// `plant-output` service and the plant's publisher on it) once a controller accepted the
    /// descriptor: before that the plant holds only the handshake channels, so that a
    /// controller of another version reads the version instead of meeting a payload type it
    /// cannot open (PROTOCOL.md §3). Idempotent. Default: nothing to open.
    fn open_data(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// Whether a controller is connected to receive [`PlantOutput`]s, so that the first sample is
    /// not lost (iceoryx2 delivers a history-0 sample only to subscribers connected at `send`).
    fn controller_connected(&mut self) -> Result<bool, TransportError>;

    /// Whether a controller still holds its end of the command channel: the peer-liveness hook
    /// (issue 6 builds the watchdogs on it). A transport that cannot tell returns `true`.
    fn peer_present(&mut self) -> Result<bool, TransportError>;

    /// Asks whether the controller is dead or only slow, when the plant's watchdog trips. The
    /// answer comes later from [`poll_peer_state`](Self::poll_peer_state): iceoryx2's dead-node
    /// detection reads node files and removes a dead controller's stale resources, which takes
    /// milliseconds, so it runs on a helper thread, never on the loop thread. Never blocks.
    /// Default: nothing to do.
    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// The answer to the last [`ask_peer_state`](Self::ask_peer_state), once it is there. Never
    /// blocks. Default: at once, from [`peer_present`](Self::peer_present).
    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(Some(PeerState::from_presence(self.peer_present()?)))
    }

    /// Publishes y_k. The caller has stamped `t_pub_ns` just before the call.
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError>;

    /// The next queued [`Command`], oldest first, or `None`. Never blocks.
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError>;

    /// Blocks until a command may have arrived or `timeout` passed (the `blocking` wait). A
    /// spurious return is allowed; callers poll [`receive_command`](Self::receive_command) after.
    fn block_for_command(&mut self, timeout: Duration) -> Result<(), TransportError>;

    /// Publishes the plant's true state of the tick, for recorders.
    fn publish_telemetry(&mut self, t: &Telemetry) -> Result<(), TransportError>;

    /// The controller's clock as this side sees it ([`PeerClock`]): shared on one host (the
    /// default), estimated or unknown where the two ends may be two hosts (zenoh). Never blocks,
    /// never allocates.
    fn peer_clock(&self) -> PeerClock {
        PeerClock::Shared
    }

    /// Called once per tick when the tick's work is done and nothing is awaited: a transport may
    /// prepare its next send here (iceoryx2 loans the next y slot). Default: nothing.
    fn idle(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// Waits for a command with `plan`'s strategy: expected around `expected_ns`, given up at
    /// `deadline_ns` (see [`wait::receive`]).
    fn wait_command<C: Clock + ?Sized>(
        &mut self,
        clock: &C,
        plan: &WaitPlan,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> Result<Received<Command>, TransportError>
    where
        Self: Sized,
    {
        wait::receive(
            self,
            clock,
            plan,
            expected_ns,
            deadline_ns,
            Self::receive_command,
            Self::block_for_command,
        )
    }
}

/// The controller's end of a loop.
pub trait ControllerTransport {
    /// The transport's name as `--transport` spells it (`iceoryx2`).
    fn name(&self) -> &'static str;

    /// The newest [`PlantDescriptor`], if one arrived (a late controller still gets the last one
    /// published: iceoryx2 history 1, or the plant's resend).
    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError>;

    /// Publishes the controller's answer to a descriptor.
    fn publish_hello(&mut self, h: &ControllerHello) -> Result<(), TransportError>;

    /// Opens the data channel whose payload changes with the protocol version (iceoryx2: the
    /// `plant-output` service and the controller's subscriber on it) once the controller
    /// accepted a descriptor, before it answers (see [`PlantTransport::open_data`]). Idempotent.
    /// Default: nothing to open.
    fn open_data(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// Whether a plant still holds its end of the output channel: the peer-liveness hook. A
    /// transport that cannot tell returns `true`.
    fn peer_present(&mut self) -> Result<bool, TransportError>;

    /// When no plant announced itself: what the transport can see of the loop's other end, in
    /// words, for the `plant_timeout` reason (`None`: nothing to add). Allocates; call it once,
    /// off the loop.
    fn describe_absent_plant(&mut self) -> Option<String> {
        None
    }

    /// Asks whether the plant is dead or only slow, when the controller's watchdog trips (see
    /// [`PlantTransport::ask_peer_state`]: answered off the loop thread). Never blocks.
    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// The answer to the last [`ask_peer_state`](Self::ask_peer_state), once it is there. Never
    /// blocks. Default: at once, from [`peer_present`](Self::peer_present).
    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(Some(PeerState::from_presence(self.peer_present()?)))
    }

    /// The next queued [`PlantOutput`], oldest first, or `None`. Never blocks.
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError>;

    /// Blocks until a sample may have arrived or `timeout` passed (the `blocking` wait).
    fn block_for_output(&mut self, timeout: Duration) -> Result<(), TransportError>;

    /// Publishes v_k. The caller has stamped `t_pub_ns` just before the call.
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError>;

    /// The plant's clock as the controller sees it ([`PeerClock`]): shared on one host (the
    /// default); over zenoh, the offset estimated from round trips ([`clock_sync`]), unknown
    /// until the first one. The controller maps the plant's stamps with it. Never blocks, never
    /// allocates.
    fn peer_clock(&self) -> PeerClock {
        PeerClock::Shared
    }

    /// Called once per sample when the command is out and its bookkeeping done: a transport may
    /// prepare its next send here (iceoryx2 loans the next v slot). Default: nothing.
    fn idle(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// Waits for a sample with `plan`'s strategy (see [`wait::receive`]).
    fn wait_output<C: Clock + ?Sized>(
        &mut self,
        clock: &C,
        plan: &WaitPlan,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> Result<Received<PlantOutput>, TransportError>
    where
        Self: Sized,
    {
        wait::receive(
            self,
            clock,
            plan,
            expected_ns,
            deadline_ns,
            Self::receive_output,
            Self::block_for_output,
        )
    }
}
