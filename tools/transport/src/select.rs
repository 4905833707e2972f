//! Choosing a transport at run time: `--transport iceoryx2|udp|uds|zenoh`.
//!
//! [`TransportKind`] is the flag's value; [`open_plant`] and [`open_controller`] open the chosen
//! implementation with its options from the environment ([`Iceoryx2Options::from_env`],
//! [`UdpOptions::from_env`], [`UdsOptions::from_env`], [`ZenohOptions::from_env`]; a daemon
//! passes its config file's `[zenoh]` table to [`open_plant_with`]) and return it as [`AnyPlant`] /
//! [`AnyController`], enums that implement the transport traits by delegating to the one inside.
//! The nodes stay generic over the traits and never name an implementation; the enum costs one
//! well-predicted branch per call.
//!
//! ```no_run
//! use fuzzloop_transport::select::{open_plant, TransportKind};
//! use fuzzloop_transport::PlantTransport;
//!
//! let kind: TransportKind = "uds".parse().unwrap();
//! let plant = open_plant(kind, "example1", false)?;
//! assert_eq!(plant.name(), "uds");
//! # Ok::<(), fuzzloop_transport::TransportError>(())
//! ```

use std::time::Duration;

use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};

use crate::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use crate::socket::{SocketController, SocketPlant};
use crate::udp::UdpOptions;
use crate::uds::UdsOptions;
use crate::zenoh_link::{ZenohController, ZenohOptions, ZenohPlant};
use crate::{ControllerTransport, PeerClock, PlantTransport, TransportError};

/// Which transport a loop runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum TransportKind {
    /// iceoryx2 zero-copy shared memory (the default).
    #[default]
    Iceoryx2,
    /// UDP datagrams on 127.0.0.1.
    Udp,
    /// Unix datagram sockets.
    Uds,
    /// zenoh over TCP (or TLS, or Unix stream sockets): the two daemons may run on two hosts.
    Zenoh,
}

impl TransportKind {
    /// Every transport, the default first.
    pub const ALL: [TransportKind; 4] = [
        TransportKind::Iceoryx2,
        TransportKind::Udp,
        TransportKind::Uds,
        TransportKind::Zenoh,
    ];

    /// The name as `--transport` and `bench.json` spell it.
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Udp => crate::udp::NAME,
            TransportKind::Uds => crate::uds::NAME,
            TransportKind::Zenoh => crate::zenoh_link::NAME,
        }
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A `--transport` value that is none of `iceoryx2`, `udp`, `uds`, `zenoh`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown transport `{0}`: expected iceoryx2, udp, uds or zenoh")]
pub struct UnknownTransport(pub String);

impl std::str::FromStr for TransportKind {
    type Err = UnknownTransport;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TransportKind::ALL
            .into_iter()
            .find(|k| k.name() == s.trim())
            .ok_or_else(|| UnknownTransport(s.to_owned()))
    }
}

/// Opens the plant's end of loop `loop_name` on `kind`. `listen`: the plant waits with
/// `blocking` (iceoryx2 then creates its event listener; the sockets need nothing). The
/// handshake channels first: call [`PlantTransport::open_data`] once a controller accepted.
/// Zenoh's settings come from the environment ([`ZenohOptions::from_env`]).
pub fn open_plant(
    kind: TransportKind,
    loop_name: &str,
    listen: bool,
) -> Result<AnyPlant, TransportError> {
    let zenoh = match kind {
        TransportKind::Zenoh => ZenohOptions::from_env(loop_name)?,
        _ => ZenohOptions::new(loop_name),
    };
    open_plant_with(kind, loop_name, listen, &zenoh)
}

/// [`open_plant`] with zenoh's settings given (a daemon's `[zenoh]` table with the environment
/// applied; ignored by the other transports).
pub fn open_plant_with(
    kind: TransportKind,
    loop_name: &str,
    listen: bool,
    zenoh: &ZenohOptions,
) -> Result<AnyPlant, TransportError> {
    Ok(match kind {
        TransportKind::Iceoryx2 => AnyPlant::Iceoryx2(Iceoryx2Plant::open_handshake(
            &Iceoryx2Options::from_env(loop_name).listening(listen),
        )?),
        TransportKind::Udp => AnyPlant::Socket(UdpOptions::from_env(loop_name).plant()?),
        TransportKind::Uds => AnyPlant::Socket(UdsOptions::from_env(loop_name).plant()?),
        TransportKind::Zenoh => AnyPlant::Zenoh(zenoh.plant()?),
    })
}

/// Opens the controller's end of loop `loop_name` on `kind` (see [`open_plant`]).
pub fn open_controller(
    kind: TransportKind,
    loop_name: &str,
    listen: bool,
) -> Result<AnyController, TransportError> {
    let zenoh = match kind {
        TransportKind::Zenoh => ZenohOptions::from_env(loop_name)?,
        _ => ZenohOptions::new(loop_name),
    };
    open_controller_with(kind, loop_name, listen, &zenoh)
}

/// [`open_controller`] with zenoh's settings given (see [`open_plant_with`]).
pub fn open_controller_with(
    kind: TransportKind,
    loop_name: &str,
    listen: bool,
    zenoh: &ZenohOptions,
) -> Result<AnyController, TransportError> {
    Ok(match kind {
        TransportKind::Iceoryx2 => AnyController::Iceoryx2(Iceoryx2Controller::open_handshake(
            &Iceoryx2Options::from_env(loop_name).listening(listen),
        )?),
        TransportKind::Udp => AnyController::Socket(UdpOptions::from_env(loop_name).controller()?),
        TransportKind::Uds => AnyController::Socket(UdsOptions::from_env(loop_name).controller()?),
        TransportKind::Zenoh => AnyController::Zenoh(zenoh.controller()?),
    })
}

/// The plant's end of any transport.
// Opened once and held for the whole run: no Box (it would add an indirection to every call).
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum AnyPlant {
    /// iceoryx2.
    Iceoryx2(Iceoryx2Plant),
    /// UDP or a Unix datagram socket.
    Socket(SocketPlant),
    /// zenoh.
    Zenoh(ZenohPlant),
}

/// The controller's end of any transport.
// Opened once and held for the whole run: no Box (it would add an indirection to every call).
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum AnyController {
    /// iceoryx2.
    Iceoryx2(Iceoryx2Controller),
    /// UDP or a Unix datagram socket.
    Socket(SocketController),
    /// zenoh.
    Zenoh(ZenohController),
}

macro_rules! delegate {
    ($self:ident, $enum:ident, $t:ident => $e:expr) => {
        match $self {
            $enum::Iceoryx2($t) => $e,
            $enum::Socket($t) => $e,
            $enum::Zenoh($t) => $e,
        }
    };
}

impl PlantTransport for AnyPlant {
    fn name(&self) -> &'static str {
        delegate!(self, AnyPlant, t => t.name())
    }
    fn publish_descriptor(&mut self, d: &PlantDescriptor) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.publish_descriptor(d))
    }
    fn refresh(&mut self) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.refresh())
    }
    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError> {
        delegate!(self, AnyPlant, t => t.receive_hello())
    }
    fn open_data(&mut self) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.open_data())
    }
    fn controller_connected(&mut self) -> Result<bool, TransportError> {
        delegate!(self, AnyPlant, t => t.controller_connected())
    }
    fn peer_present(&mut self) -> Result<bool, TransportError> {
        delegate!(self, AnyPlant, t => t.peer_present())
    }
    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.ask_peer_state())
    }
    fn poll_peer_state(&mut self) -> Result<Option<crate::PeerState>, TransportError> {
        delegate!(self, AnyPlant, t => t.poll_peer_state())
    }
    #[inline]
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.publish_output(y))
    }
    #[inline]
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        delegate!(self, AnyPlant, t => t.receive_command())
    }
    fn block_for_command(&mut self, timeout: Duration) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.block_for_command(timeout))
    }
    #[inline]
    fn publish_telemetry(&mut self, tel: &Telemetry) -> Result<(), TransportError> {
        delegate!(self, AnyPlant, t => t.publish_telemetry(tel))
    }
    #[inline]
    fn peer_clock(&self) -> PeerClock {
        delegate!(self, AnyPlant, t => t.peer_clock())
    }
}

impl ControllerTransport for AnyController {
    fn name(&self) -> &'static str {
        delegate!(self, AnyController, t => t.name())
    }
    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError> {
        delegate!(self, AnyController, t => t.receive_descriptor())
    }
    fn publish_hello(&mut self, h: &ControllerHello) -> Result<(), TransportError> {
        delegate!(self, AnyController, t => t.publish_hello(h))
    }
    fn open_data(&mut self) -> Result<(), TransportError> {
        delegate!(self, AnyController, t => t.open_data())
    }
    fn peer_present(&mut self) -> Result<bool, TransportError> {
        delegate!(self, AnyController, t => t.peer_present())
    }
    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        delegate!(self, AnyController, t => t.ask_peer_state())
    }
    fn poll_peer_state(&mut self) -> Result<Option<crate::PeerState>, TransportError> {
        delegate!(self, AnyController, t => t.poll_peer_state())
    }
    fn describe_absent_plant(&mut self) -> Option<String> {
        delegate!(self, AnyController, t => t.describe_absent_plant())
    }
    #[inline]
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError> {
        delegate!(self, AnyController, t => t.receive_output())
    }
    fn block_for_output(&mut self, timeout: Duration) -> Result<(), TransportError> {
        delegate!(self, AnyController, t => t.block_for_output(timeout))
    }
    #[inline]
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError> {
        delegate!(self, AnyController, t => t.publish_command(c))
    }
    #[inline]
    fn peer_clock(&self) -> PeerClock {
        delegate!(self, AnyController, t => t.peer_clock())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print() {
        for k in TransportKind::ALL {
            assert_eq!(k.name().parse::<TransportKind>(), Ok(k));
            assert_eq!(k.to_string(), k.name());
        }
        let e = "tcp".parse::<TransportKind>().unwrap_err();
        assert!(e.to_string().contains("iceoryx2, udp, uds or zenoh"), "{e}");
        assert_eq!(TransportKind::default(), TransportKind::Iceoryx2);
    }
}
