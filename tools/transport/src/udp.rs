//! The UDP transport: the samples' `#[repr(C)]` bytes in datagrams on 127.0.0.1, the way a
//! control loop is usually written when it is split into two processes.
//!
//! Framing, channels, presence and waits are [`crate::socket`]'s. A loop's five channels are five
//! consecutive ports from a base port:
//!
//! | port     | channel        | bound by   |
//! |----------|----------------|------------|
//! | base     | `plant-output` | controller |
//! | base + 1 | `command`      | plant      |
//! | base + 2 | `descriptor`   | controller |
//! | base + 3 | `hello`        | plant      |
//! | base + 4 | `telemetry`    | a recorder |
//!
//! The base port is derived from the loop name ([`default_base_port`]: 10000..32767, below
//! Linux's ephemeral range), so that the two daemons find each other with no configuration and
//! either may start first; [`ENV_UDP_PORT`] (or [`UdpOptions::base_port`]) moves it. The pid files
//! live in `<root>/fuzzloop-<loop>.udp/` ([`crate::socket`]'s presence rule). Both data sockets are
//! `connect`ed to their peer's port, which makes a send skip the route lookup and makes each
//! socket accept its peer's datagrams only.
//!
//! ```no_run
//! use fuzzloop_transport::udp::UdpOptions;
//! use fuzzloop_transport::PlantTransport;
//!
//! let mut plant = UdpOptions::from_env("example1").plant()?;
//! assert_eq!(plant.name(), "udp");
//! # Ok::<(), fuzzloop_transport::TransportError>(())
//! ```

use std::path::PathBuf;

use crate::TransportError;
use crate::socket::{
    Channels, ENV_SOCKET_DIR, SockAddr, SocketController, SocketPlant, TelemetryReceiver, loop_dir,
    setup,
};

/// The environment variable the daemons read for [`UdpOptions::base_port`].
pub const ENV_UDP_PORT: &str = "FUZZLOOP_UDP_PORT";
/// The transport's name, as `--transport` spells it.
pub const NAME: &str = "udp";

/// The lowest base port [`default_base_port`] picks.
const PORT_LOW: u16 = 10_000;
/// Base ports are multiples of 8 apart; this many slots fit below 32768.
const PORT_SLOTS: u64 = 2_750;

/// The base port of loop `loop_name`: 10000 + 8·(FNV-1a(name) mod 2750).
pub fn default_base_port(loop_name: &str) -> u16 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in loop_name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    PORT_LOW + 8 * (h % PORT_SLOTS) as u16
}

/// Where a loop's UDP channels are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpOptions {
    /// The loop name (`loop.name`).
    pub loop_name: String,
    /// The first of the five ports; `None`: [`default_base_port`] of the loop name.
    pub base_port: Option<u16>,
    /// The root of the per-loop directories (pid files); `None`: the temporary directory.
    pub dir: Option<PathBuf>,
}

impl UdpOptions {
    /// Loop `loop_name`, its default ports, pid files under `/tmp`.
    pub fn new(loop_name: &str) -> Self {
        UdpOptions {
            loop_name: loop_name.to_owned(),
            base_port: None,
            dir: None,
        }
    }

    /// As [`new`](Self::new), with the base port from [`ENV_UDP_PORT`] and the root from
    /// [`ENV_SOCKET_DIR`] when they are set and not empty (an unparsable port is ignored here and
    /// refused by [`plant`](Self::plant) / [`controller`](Self::controller)).
    pub fn from_env(loop_name: &str) -> Self {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        UdpOptions {
            base_port: var(ENV_UDP_PORT).map(|p| p.trim().parse().unwrap_or(0)),
            dir: var(ENV_SOCKET_DIR).map(PathBuf::from),
            ..Self::new(loop_name)
        }
    }

    /// The base port in use.
    pub fn port(&self) -> u16 {
        self.base_port
            .unwrap_or_else(|| default_base_port(&self.loop_name))
    }

    fn channels(&self) -> Result<Channels, TransportError> {
        let base = self.port();
        if base == 0 || base > u16::MAX - 4 {
            return Err(setup(
                format!("UDP base port {base}"),
                format!("must be 1..={} ({ENV_UDP_PORT})", u16::MAX - 4),
            ));
        }
        Ok(Channels {
            plant_output: SockAddr::localhost(base),
            command: SockAddr::localhost(base + 1),
            descriptor: SockAddr::localhost(base + 2),
            hello: SockAddr::localhost(base + 3),
            telemetry: SockAddr::localhost(base + 4),
        })
    }

    fn dir(&self) -> Result<PathBuf, TransportError> {
        loop_dir(self.dir.as_deref(), &self.loop_name, NAME)
    }

    /// Opens the plant's end: binds `command` and `hello`, takes `plant.pid`.
    /// [`TransportError::Busy`] when another plant runs on the loop or a port is taken.
    pub fn plant(&self) -> Result<SocketPlant, TransportError> {
        let ch = self.channels()?;
        SocketPlant::open(NAME, &self.loop_name, &self.dir()?, &ch)
    }

    /// Opens the controller's end: binds `plant-output` and `descriptor`, takes
    /// `controller.pid`.
    pub fn controller(&self) -> Result<SocketController, TransportError> {
        let ch = self.channels()?;
        SocketController::open(NAME, &self.loop_name, &self.dir()?, &ch)
    }

    /// Opens a recorder's end of the telemetry channel (binds `telemetry`).
    pub fn telemetry_receiver(&self) -> Result<TelemetryReceiver, TransportError> {
        let ch = self.channels()?;
        TelemetryReceiver::open(&ch, &self.dir()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_ports_are_spread_below_the_ephemeral_range() {
        let mut seen = std::collections::BTreeSet::new();
        for i in 0..200 {
            let p = default_base_port(&format!("loop-{i}"));
            assert!((PORT_LOW..32_768 - 8).contains(&p), "{p}");
            assert_eq!((p - PORT_LOW) % 8, 0);
            seen.insert(p);
        }
        assert!(seen.len() > 180, "{} distinct of 200", seen.len());
        assert_eq!(default_base_port("example1"), default_base_port("example1"));
    }

    #[test]
    fn a_bad_port_is_refused() {
        let mut o = UdpOptions::new("x");
        o.base_port = Some(0);
        assert!(matches!(o.plant(), Err(TransportError::Setup { .. })));
        o.base_port = Some(65_534);
        assert!(matches!(o.controller(), Err(TransportError::Setup { .. })));
    }
}
