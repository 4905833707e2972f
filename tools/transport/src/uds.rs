//! The Unix-datagram transport: the samples' `#[repr(C)]` bytes in `AF_UNIX` `SOCK_DGRAM`
//! datagrams through socket files in the loop's directory.
//!
//! Framing, channels, presence and waits are [`crate::socket`]'s. A loop's files are in
//! `<root>/fuzzloop-<loop>.uds/` (root `/tmp`, or [`ENV_SOCKET_DIR`]):
//!
//! | file                 | channel        | bound by   |
//! |----------------------|----------------|------------|
//! | `plant-output.sock`  | `plant-output` | controller |
//! | `command.sock`       | `command`      | plant      |
//! | `descriptor.sock`    | `descriptor`   | controller |
//! | `hello.sock`         | `hello`        | plant      |
//! | `telemetry.sock`     | `telemetry`    | a recorder |
//! | `plant.pid`, `controller.pid` | presence | each side |
//!
//! A side removes its files when it drops, and the directory goes with the last side. A socket
//! is `connect`ed to its peer's file as soon as that file exists (a Unix datagram `connect` needs
//! the peer bound), and again after the peer restarted; until then a send is dropped.
//!
//! ```no_run
//! use fuzzloop_transport::uds::UdsOptions;
//! use fuzzloop_transport::ControllerTransport;
//!
//! let mut controller = UdsOptions::from_env("example1").controller()?;
//! assert_eq!(controller.name(), "uds");
//! # Ok::<(), fuzzloop_transport::TransportError>(())
//! ```

use std::path::PathBuf;

use crate::TransportError;
pub use crate::socket::ENV_SOCKET_DIR;
use crate::socket::{
    Channels, SockAddr, SocketController, SocketPlant, TelemetryReceiver, loop_dir,
};

/// The transport's name, as `--transport` spells it.
pub const NAME: &str = "uds";

/// Where a loop's Unix sockets are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdsOptions {
    /// The loop name (`loop.name`).
    pub loop_name: String,
    /// The root of the per-loop directories; `None`: the temporary directory (`/tmp`).
    pub dir: Option<PathBuf>,
}

impl UdsOptions {
    /// Loop `loop_name`, its directory under `/tmp`.
    pub fn new(loop_name: &str) -> Self {
        UdsOptions {
            loop_name: loop_name.to_owned(),
            dir: None,
        }
    }

    /// As [`new`](Self::new), with the root from [`ENV_SOCKET_DIR`] when it is set and not empty.
    pub fn from_env(loop_name: &str) -> Self {
        UdsOptions {
            dir: std::env::var(ENV_SOCKET_DIR)
                .ok()
                .filter(|v| !v.is_empty())
                .map(PathBuf::from),
            ..Self::new(loop_name)
        }
    }

    /// The loop's directory, `<root>/fuzzloop-<loop>.uds`.
    pub fn loop_dir(&self) -> Result<PathBuf, TransportError> {
        loop_dir(self.dir.as_deref(), &self.loop_name, NAME)
    }

    fn channels(&self) -> Result<Channels, TransportError> {
        let d = self.loop_dir()?;
        Ok(Channels {
            plant_output: SockAddr::unix(&d.join("plant-output.sock"))?,
            command: SockAddr::unix(&d.join("command.sock"))?,
            descriptor: SockAddr::unix(&d.join("descriptor.sock"))?,
            hello: SockAddr::unix(&d.join("hello.sock"))?,
            telemetry: SockAddr::unix(&d.join("telemetry.sock"))?,
        })
    }

    /// Opens the plant's end: takes `plant.pid`, binds `command.sock` and `hello.sock`.
    /// [`TransportError::Busy`] when another plant runs on the loop.
    pub fn plant(&self) -> Result<SocketPlant, TransportError> {
        let ch = self.channels()?;
        SocketPlant::open(NAME, &self.loop_name, &self.loop_dir()?, &ch)
    }

    /// Opens the controller's end: takes `controller.pid`, binds `plant-output.sock` and
    /// `descriptor.sock`.
    pub fn controller(&self) -> Result<SocketController, TransportError> {
        let ch = self.channels()?;
        SocketController::open(NAME, &self.loop_name, &self.loop_dir()?, &ch)
    }

    /// Opens a recorder's end of the telemetry channel (binds `telemetry.sock`).
    pub fn telemetry_receiver(&self) -> Result<TelemetryReceiver, TransportError> {
        let ch = self.channels()?;
        TelemetryReceiver::open(&ch, &self.loop_dir()?)
    }
}
