//! The zenoh transport (`--transport zenoh`, issue 12): the same `#[repr(C)]` sample bytes as the
//! shared-memory protocol, published on zenoh key expressions, so that the two daemons can run on
//! two hosts. docs/zenoh.md is the user's guide; PROTOCOL.md, "Over zenoh", the mapping.
//!
//! # Key expressions
//!
//! | key expression                  | sent by    | payload                       | QoS                              |
//! |---------------------------------|------------|-------------------------------|----------------------------------|
//! | `fuzzloop/<loop>/plant-output`  | plant      | [`PlantOutput`], 200 bytes    | Drop, express, RealTime          |
//! | `fuzzloop/<loop>/command`       | controller | [`Command`], 112 bytes        | Drop, express, RealTime          |
//! | `fuzzloop/<loop>/telemetry`     | plant      | [`Telemetry`], 424 bytes      | Drop, express, Data              |
//! | `fuzzloop/<loop>/descriptor`    | plant      | [`PlantDescriptor`], 400 bytes| Block, reliable                  |
//! | `fuzzloop/<loop>/hello`         | controller | [`ControllerHello`], 64 bytes | Block, reliable                  |
//! | `fuzzloop/<loop>/clock/ping`    | controller | 3 × u64 (t1, 0, 0)            | Drop, express, RealTime          |
//! | `fuzzloop/<loop>/clock/pong`    | plant      | 3 × u64 (t1, t2, t3)          | Drop, express, RealTime          |
//!
//! The payload is the sample's bytes exactly, no header: the key expression says what it is,
//! and a payload of another size is a protocol mismatch, counted ([`ZenohPlant::mismatched`])
//! and dropped, never a panic.
//!
//! # Presence: liveliness tokens
//!
//! Each side declares the liveliness token `fuzzloop/<loop>/plant/<zenoh id>` (or
//! `.../controller/<zenoh id>`) and subscribes to its peer's (`fuzzloop/<loop>/controller/*`).
//! What iceoryx2's `max_publishers = 1` gave: a plant that finds another plant's token when it
//! opens is refused with [`TransportError::Busy`] (peers do not pass one peer's token on to
//! another, so the plant also asks the controller's queryable `fuzzloop/<loop>/presence/plant`,
//! answered with the plant tokens the controller sees; a second controller finds its listening
//! port taken, or the other controller's token); `peer_present` is "the peer's token is there", and
//! `poll_peer_state` answers `alive` while it is, `dead` once a token seen is gone (the process
//! was killed, or the link stopped: zenoh withdraws a token when its session's lease expires,
//! [`LEASE_MS`]), `gone` if none was ever seen.
//!
//! # Handshake: resend instead of history
//!
//! iceoryx2 keeps the last descriptor for a late controller (history 1). Zenoh keeps nothing:
//! the plant re-sends its descriptor every `DESCRIPTOR_RESEND_PERIOD_MS` until a hello answers
//! (tools/node's handshake already does, for the sockets), and the controller answers every
//! descriptor it receives again with the same hello ([`ZenohController::receive_descriptor`]
//! replays its last hello to a descriptor of the run it answered), so that a hello lost before
//! the plant's subscriber was connected is sent again.
//!
//! # Clocks
//!
//! Across hosts there is no shared CLOCK_MONOTONIC. The controller's link pings the plant every
//! [`PING_PERIOD`] on a helper thread; the plant's answers in the zenoh callback, and the
//! controller keeps the offset of the plant's clock from the round trip of smallest delay
//! ([`crate::clock_sync`]): [`ControllerTransport::peer_clock`] answers it, and the plant's link
//! answers [`PeerClock::Unknown`] (the plant checks no controller stamp against its clock).
//! One-way latencies are not reported over zenoh (their figure would mix two clocks).
//!
//! # Receiving, threads, allocations
//!
//! Each subscriber is a callback that copies a payload of the right size into a fixed ring
//! ([`INBOX_CAPACITY`] samples: the oldest is dropped when a peer sends faster than the loop
//! reads) and wakes a condition variable: memory stays bounded whatever a peer sends (and zenoh
//! itself refuses messages over [`MAX_MESSAGE_SIZE`]). `receive_*` takes from the ring and never
//! blocks; `block_for_*` waits on the condition variable with the timeout.
//!
//! Zenoh runs its own threads (tokio runtimes: `app`, `acc`, `tx`, `rx` ×2, `net`, and a timer;
//! `ZENOH_RUNTIME` reconfigures them) plus this link's ping thread on the controller. They are
//! started when the link opens, before the daemon pins its loop thread, so they are not pinned:
//! they share the two cores with the two loop threads. Unlike the other transports, a send and a
//! receive allocate inside zenoh (the payload buffer, the routing): the loop's no-allocation rule
//! is exempted for the zenoh link, and the count per sample is measured and reported
//! (tests/tests/suite/transport_zenoh.rs, docs/zenoh.md).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use ::zenoh::Wait;
use ::zenoh::liveliness::LivelinessToken;
use ::zenoh::pubsub::{Publisher, Subscriber};
use ::zenoh::qos::{CongestionControl, Priority};
use ::zenoh::query::Queryable;
use ::zenoh::sample::{Sample, SampleKind};
use ::zenoh::{Config, Session};
use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};
use fuzzloop_rt::config::{ConfigError, ZenohMode, ZenohSection, check_endpoints};

use crate::clock_sync::{OffsetEstimator, PeerClock};
use crate::socket::Wire;
use crate::{ControllerTransport, PeerState, PlantTransport, TransportError};

/// The transport's name, as `--transport` spells it.
pub const NAME: &str = "zenoh";
/// Overrides `zenoh.listen` (comma-separated endpoints).
pub const ENV_LISTEN: &str = "FUZZLOOP_ZENOH_LISTEN";
/// Overrides `zenoh.connect` (comma-separated endpoints).
pub const ENV_CONNECT: &str = "FUZZLOOP_ZENOH_CONNECT";
/// Overrides `zenoh.config` (a zenoh JSON5 config file).
pub const ENV_CONFIG: &str = "FUZZLOOP_ZENOH_CONFIG";
/// Overrides `zenoh.mode` (`peer` or `client`).
pub const ENV_MODE: &str = "FUZZLOOP_ZENOH_MODE";

/// The lowest port [`default_port`] picks.
pub const PORT_LOW: u16 = 17_000;
/// How many ports [`default_port`] spreads the loops over (17000..27000).
pub const PORT_SPAN: u64 = 10_000;
/// Samples each receive ring holds.
pub const INBOX_CAPACITY: usize = 64;
/// The largest message zenoh accepts from a peer (`transport/link/rx/max_message_size`): the
/// largest sample is 424 bytes.
pub const MAX_MESSAGE_SIZE: usize = 65_536;
/// The session lease (`transport/link/tx/lease`): a peer whose link is silent this long is
/// dropped, and its liveliness token with it.
pub const LEASE_MS: u64 = 2_000;
/// How often the controller pings the plant for the clock offset (every 10 ms for the first
/// [`PING_FAST`] pings).
pub const PING_PERIOD: Duration = Duration::from_millis(100);
/// Pings sent fast at the start, so that the estimate is there before the loop starts.
pub const PING_FAST: u32 = 20;
/// How long a plant waits at open to see the controller's token before it looks for another
/// plant (it opens anyway after: the controller may start later).
pub const OPEN_CONNECT_WAIT: Duration = Duration::from_millis(1_000);
/// How long the liveliness query for another plant (controller) waits for answers.
pub const RIVAL_QUERY_TIMEOUT: Duration = Duration::from_millis(500);

/// The port of loop `loop_name`: 17000 + FNV-1a(name) mod 10000 (above the UDP transport's
/// 10000..32767 grid would collide; these are any port, the UDP ones multiples of 8 from 10000:
/// the two may meet on one port only when a UDP loop and a zenoh loop run at once).
pub fn default_port(loop_name: &str) -> u16 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in loop_name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    PORT_LOW + (h % PORT_SPAN) as u16
}

/// Which end of the loop a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The plant: connects.
    Plant,
    /// The controller: listens.
    Controller,
}

impl Side {
    fn name(self) -> &'static str {
        match self {
            Side::Plant => "plant",
            Side::Controller => "controller",
        }
    }

    fn peer(self) -> Side {
        match self {
            Side::Plant => Side::Controller,
            Side::Controller => Side::Plant,
        }
    }
}

/// Where and how a loop's zenoh sessions meet: the `[zenoh]` table with the environment's
/// overrides applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohOptions {
    /// The loop name (`loop.name`).
    pub loop_name: String,
    /// `peer` or `client`.
    pub mode: ZenohMode,
    /// Where the controller listens; `None`: `tcp/127.0.0.1:<default_port>`.
    pub listen: Option<Vec<String>>,
    /// Where the plant connects; `None`: `tcp/127.0.0.1:<default_port>`.
    pub connect: Option<Vec<String>>,
    /// A zenoh config file, the base of the session's config.
    pub config: Option<PathBuf>,
}

impl ZenohOptions {
    /// Loop `loop_name` with the defaults: one host, the port derived from the name.
    pub fn new(loop_name: &str) -> Self {
        Self::from_section(loop_name, &ZenohSection::default())
    }

    /// The `[zenoh]` table's settings (no environment).
    pub fn from_section(loop_name: &str, s: &ZenohSection) -> Self {
        ZenohOptions {
            loop_name: loop_name.to_owned(),
            mode: s.mode,
            listen: s.listen.clone(),
            connect: s.connect.clone(),
            config: s.config.clone(),
        }
    }

    /// Applies the environment's overrides ([`ENV_LISTEN`], [`ENV_CONNECT`], [`ENV_CONFIG`],
    /// [`ENV_MODE`]; empty means unset), checked: an error names the variable.
    pub fn with_env(self) -> Result<Self, ConfigError> {
        self.with_vars(|k| std::env::var(k).ok())
    }

    /// [`with_env`](Self::with_env) over any variable lookup (tests).
    pub fn with_vars(mut self, var: impl Fn(&str) -> Option<String>) -> Result<Self, ConfigError> {
        let var = |k: &str| var(k).filter(|v| !v.trim().is_empty());
        let list = |k: &str, v: String| -> Result<Vec<String>, ConfigError> {
            let l: Vec<String> = v.split(',').map(|e| e.trim().to_owned()).collect();
            check_endpoints(k, &l)?;
            Ok(l)
        };
        if let Some(v) = var(ENV_LISTEN) {
            self.listen = Some(list(ENV_LISTEN, v)?);
        }
        if let Some(v) = var(ENV_CONNECT) {
            self.connect = Some(list(ENV_CONNECT, v)?);
        }
        if let Some(v) = var(ENV_MODE) {
            self.mode = v.parse().map_err(|m| ConfigError::invalid(ENV_MODE, m))?;
        }
        if let Some(v) = var(ENV_CONFIG) {
            let p = PathBuf::from(v.trim());
            if !p.is_file() {
                return Err(ConfigError::invalid(
                    ENV_CONFIG,
                    format!("{}: no such file", p.display()),
                ));
            }
            self.config = Some(p);
        }
        Ok(self)
    }

    /// The defaults with the environment's overrides (`fuzzloop bench`, and any caller without
    /// a config file); a bad variable is a [`TransportError::Setup`] naming it.
    pub fn from_env(loop_name: &str) -> Result<Self, TransportError> {
        Self::new(loop_name)
            .with_env()
            .map_err(|e| TransportError::Setup {
                what: "the zenoh settings".into(),
                reason: e.to_string(),
            })
    }

    fn default_endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", default_port(&self.loop_name))
    }

    /// The controller's listening endpoints.
    pub fn listen_endpoints(&self) -> Vec<String> {
        self.listen
            .clone()
            .unwrap_or_else(|| vec![self.default_endpoint()])
    }

    /// The plant's endpoints to connect to.
    pub fn connect_endpoints(&self) -> Vec<String> {
        self.connect
            .clone()
            .unwrap_or_else(|| vec![self.default_endpoint()])
    }

    /// The zenoh config of `side`'s session: the config file (or zenoh's defaults), with
    /// fuzzloop's keys on top: `mode`; the controller listens on
    /// [`listen_endpoints`](Self::listen_endpoints) and connects nowhere, the plant connects to
    /// [`connect_endpoints`](Self::connect_endpoints) and listens nowhere; multicast scouting and
    /// gossip off (a loop reaches nothing it was not given); the lease [`LEASE_MS`]; messages at
    /// most [`MAX_MESSAGE_SIZE`].
    pub fn zenoh_config(&self, side: Side) -> Result<Config, TransportError> {
        let mut c = match &self.config {
            Some(p) => Config::from_file(p).map_err(|e| {
                setup(
                    format!("the zenoh config file {}", p.display()),
                    e.to_string(),
                )
            })?,
            None => Config::default(),
        };
        let json = |l: &[String]| {
            let quoted: Vec<String> = l.iter().map(|e| format!("{e:?}")).collect();
            format!("[{}]", quoted.join(","))
        };
        let (listen, connect) = match side {
            Side::Controller => (json(&self.listen_endpoints()), "[]".to_owned()),
            Side::Plant => ("[]".to_owned(), json(&self.connect_endpoints())),
        };
        let keys = [
            ("mode", format!("{:?}", self.mode.name())),
            ("listen/endpoints", listen),
            ("connect/endpoints", connect),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("scouting/gossip/enabled", "false".to_owned()),
            ("transport/link/tx/lease", LEASE_MS.to_string()),
            (
                "transport/link/rx/max_message_size",
                MAX_MESSAGE_SIZE.to_string(),
            ),
        ];
        for (k, v) in keys {
            c.insert_json5(k, &v)
                .map_err(|e| setup(format!("the zenoh setting {k} = {v}"), e.to_string()))?;
        }
        Ok(c)
    }

    /// Opens the plant's end (connects to the controller, declares `fuzzloop/<loop>/plant/<id>`).
    /// [`TransportError::Busy`] when another plant's token is on the loop.
    pub fn plant(&self) -> Result<ZenohPlant, TransportError> {
        ZenohPlant::open(self)
    }

    /// Opens the controller's end (listens). [`TransportError::Busy`] when the endpoint is taken
    /// or another controller's token is on the loop.
    pub fn controller(&self) -> Result<ZenohController, TransportError> {
        ZenohController::open(self)
    }
}

fn setup(what: impl Into<String>, reason: impl Into<String>) -> TransportError {
    TransportError::Setup {
        what: what.into(),
        reason: reason.into(),
    }
}

/// A fixed ring of received samples, filled by a zenoh callback, drained by the loop.
struct Inbox<T> {
    ring: Mutex<Ring<T>>,
    ready: Condvar,
    mismatched: AtomicU64,
    overflowed: AtomicU64,
}

struct Ring<T> {
    buf: Vec<T>,
    head: usize,
    len: usize,
}

impl<T: Wire + Default> Inbox<T> {
    fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Inbox {
            ring: Mutex::new(Ring {
                buf: vec![T::default(); capacity],
                head: 0,
                len: 0,
            }),
            ready: Condvar::new(),
            mismatched: AtomicU64::new(0),
            overflowed: AtomicU64::new(0),
        })
    }

    /// The callback's work: a payload of `size_of::<T>()` bytes is queued, any other counted.
    fn offer(&self, sample: &Sample) {
        let bytes = sample.payload().to_bytes();
        let Some(v) = from_bytes::<T>(&bytes) else {
            self.mismatched.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let mut r = self.ring.lock().unwrap_or_else(|p| p.into_inner());
        let cap = r.buf.len();
        if r.len == cap {
            r.head = (r.head + 1) % cap;
            r.len -= 1;
            self.overflowed.fetch_add(1, Ordering::Relaxed);
        }
        let at = (r.head + r.len) % cap;
        r.buf[at] = v;
        r.len += 1;
        drop(r);
        self.ready.notify_one();
    }

    /// The oldest queued sample.
    fn pop_oldest(&self) -> Option<T> {
        let mut r = self.ring.lock().unwrap_or_else(|p| p.into_inner());
        if r.len == 0 {
            return None;
        }
        let v = r.buf[r.head];
        r.head = (r.head + 1) % r.buf.len();
        r.len -= 1;
        Some(v)
    }

    /// The newest queued sample; the older ones are dropped.
    fn pop_newest(&self) -> Option<T> {
        let mut r = self.ring.lock().unwrap_or_else(|p| p.into_inner());
        if r.len == 0 {
            return None;
        }
        let v = r.buf[(r.head + r.len - 1) % r.buf.len()];
        r.len = 0;
        Some(v)
    }

    /// Waits until a sample is queued or `timeout` passed.
    fn block(&self, timeout: Duration) {
        let r = self.ring.lock().unwrap_or_else(|p| p.into_inner());
        if r.len > 0 {
            return;
        }
        let _ = self
            .ready
            .wait_timeout_while(r, timeout, |r| r.len == 0)
            .unwrap_or_else(|p| p.into_inner());
    }
}

/// A `T` out of exactly `size_of::<T>()` bytes, or `None`.
fn from_bytes<T: Wire>(b: &[u8]) -> Option<T> {
    if b.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: the length is right; every bit pattern is a valid `T` (the `Wire` contract);
    // read_unaligned does not need the bytes to be aligned.
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) })
}

/// The bytes of a `T`.
fn as_bytes<T: Wire>(v: &T) -> &[u8] {
    // SAFETY: `T: Wire` has no padding, so all its bytes are initialised.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The peer's liveliness token, watched by a liveliness subscriber (its callback runs on a zenoh
/// thread, never on the loop's).
#[derive(Default)]
struct PeerWatch {
    live: AtomicU32,
    seen: AtomicBool,
    /// The peer tokens' keys (the controller answers presence queries with them).
    keys: Mutex<Vec<String>>,
}

impl PeerWatch {
    fn on(&self, s: &Sample) {
        let key = s.key_expr().to_string();
        let mut keys = self.keys.lock().unwrap_or_else(|p| p.into_inner());
        match s.kind() {
            SampleKind::Put => {
                keys.push(key);
                self.live.fetch_add(1, Ordering::AcqRel);
                self.seen.store(true, Ordering::Release);
            }
            SampleKind::Delete => {
                keys.retain(|k| *k != key);
                let _ = self
                    .live
                    .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
            }
        }
    }

    fn keys(&self) -> Vec<String> {
        self.keys.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    fn present(&self) -> bool {
        self.live.load(Ordering::Acquire) > 0
    }

    fn state(&self) -> PeerState {
        if self.present() {
            PeerState::Alive { pid: None }
        } else if self.seen.load(Ordering::Acquire) {
            PeerState::Dead {
                pid: None,
                cleaned: false,
            }
        } else {
            PeerState::Gone
        }
    }
}

/// What both ends hold: the session, the own token, the peer's watch. Field order is drop
/// order: the token and the subscriber before the session.
struct Common {
    _token: LivelinessToken,
    /// The controller's answer to a plant that asks whether another plant is on the loop.
    _presence: Option<Queryable<()>>,
    _peer_sub: Subscriber<()>,
    peer: Arc<PeerWatch>,
    keys: Keys,
    session: Session,
}

/// The loop's key expressions.
struct Keys {
    output: String,
    command: String,
    telemetry: String,
    descriptor: String,
    hello: String,
    ping: String,
    pong: String,
}

impl Keys {
    fn new(loop_name: &str) -> Result<Self, TransportError> {
        fuzzloop_protocol::services::check_loop_name(loop_name)?;
        let k = |what: &str| fuzzloop_protocol::services::service_name_string(loop_name, what);
        Ok(Keys {
            output: k("plant-output"),
            command: k("command"),
            telemetry: k("telemetry"),
            descriptor: k("descriptor"),
            hello: k("hello"),
            ping: k("clock/ping"),
            pong: k("clock/pong"),
        })
    }

    fn token(loop_name: &str, side: Side) -> String {
        fuzzloop_protocol::services::service_name_string(loop_name, side.name())
    }

    /// The controller's queryable that names the plants' tokens it sees.
    fn presence(loop_name: &str) -> String {
        fuzzloop_protocol::services::service_name_string(loop_name, "presence/plant")
    }
}

impl Common {
    fn open(o: &ZenohOptions, side: Side) -> Result<Self, TransportError> {
        let keys = Keys::new(&o.loop_name)?;
        if side == Side::Controller {
            probe_listen(o)?;
        }
        let config = o.zenoh_config(side)?;
        let session = ::zenoh::open(config)
            .wait()
            .map_err(|e| open_error(o, side, &*e))?;
        // The peer's token first: the plant waits (bounded) until it sees the controller's, so
        // that the controller's declarations (its presence queryable among them) are here.
        let peer = Arc::new(PeerWatch::default());
        let watch = peer.clone();
        let peer_key = format!("{}/*", Keys::token(&o.loop_name, side.peer()));
        let peer_sub = session
            .liveliness()
            .declare_subscriber(&peer_key)
            .history(true)
            .callback(move |s| watch.on(&s))
            .wait()
            .map_err(|e| setup(format!("liveliness subscriber {peer_key}"), e.to_string()))?;
        let presence = match side {
            Side::Controller => Some(answer_presence(&session, &o.loop_name, &peer)?),
            Side::Plant => {
                let until = Instant::now() + OPEN_CONNECT_WAIT;
                while Instant::now() < until && !peer.present() {
                    std::thread::sleep(Duration::from_millis(5));
                }
                None
            }
        };
        let own = Keys::token(&o.loop_name, side);
        if let Some(rival) = find_rival(&session, &o.loop_name, side)? {
            let _ = session.close().wait();
            return Err(TransportError::Busy {
                what: format!(
                    "another {} already runs on loop `{}` (zenoh token {rival})",
                    side.name(),
                    o.loop_name
                ),
                reason: "stop it, or give this loop another name (--loop-name)".into(),
            });
        }
        let token = session
            .liveliness()
            .declare_token(format!("{own}/{}", session.zid()))
            .wait()
            .map_err(|e| setup(format!("liveliness token {own}"), e.to_string()))?;
        Ok(Common {
            _token: token,
            _presence: presence,
            _peer_sub: peer_sub,
            peer,
            keys,
            session,
        })
    }

    fn publisher(&self, key: &str, control: bool) -> Result<Publisher<'static>, TransportError> {
        let b = self.session.declare_publisher(key.to_owned());
        let b = if control {
            b.congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
        } else {
            b.congestion_control(CongestionControl::Block)
                .priority(Priority::InteractiveHigh)
        };
        b.wait()
            .map_err(|e| setup(format!("zenoh publisher {key}"), e.to_string()))
    }

    fn telemetry_publisher(&self) -> Result<Publisher<'static>, TransportError> {
        self.session
            .declare_publisher(self.keys.telemetry.clone())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::Data)
            .express(true)
            .wait()
            .map_err(|e| {
                setup(
                    format!("zenoh publisher {}", self.keys.telemetry),
                    e.to_string(),
                )
            })
    }

    fn subscribe<T: Wire + Default + Send>(
        &self,
        key: &str,
        capacity: usize,
    ) -> Result<(Arc<Inbox<T>>, Subscriber<()>), TransportError> {
        let inbox = Inbox::<T>::new(capacity);
        let fill = inbox.clone();
        let sub = self
            .session
            .declare_subscriber(key.to_owned())
            .callback(move |s| fill.offer(&s))
            .wait()
            .map_err(|e| setup(format!("zenoh subscriber {key}"), e.to_string()))?;
        Ok((inbox, sub))
    }
}

/// The key of a liveliness token matching `key`, if one answers within [`RIVAL_QUERY_TIMEOUT`].
fn find_token(s: &Session, key: &str) -> Result<Option<String>, TransportError> {
    let replies = s
        .liveliness()
        .get(key)
        .timeout(RIVAL_QUERY_TIMEOUT)
        .wait()
        .map_err(|e| setup(format!("liveliness query {key}"), e.to_string()))?;
    while let Ok(r) = replies.recv() {
        if let Ok(sample) = r.result() {
            return Ok(Some(sample.key_expr().to_string()));
        }
    }
    Ok(None)
}

/// Another plant's (controller's) token on the loop, before this side declares its own: a token
/// that reaches this session (routed through the controller in client mode), or, for a plant,
/// one the controller's presence queryable names (peers do not pass one peer's token on).
fn find_rival(s: &Session, loop_name: &str, side: Side) -> Result<Option<String>, TransportError> {
    let own = Keys::token(loop_name, side);
    if let Some(r) = find_token(s, &format!("{own}/*"))? {
        return Ok(Some(r));
    }
    match side {
        Side::Plant => ask_presence(s, &Keys::presence(loop_name)),
        Side::Controller => Ok(None),
    }
}

/// Refuses a controller whose TCP (or TLS) endpoint another process listens on: zenoh's own
/// listener shares its port (`SO_REUSEPORT`), so a second controller would bind beside the first
/// and take half of the plants' connections. A plain bind, closed at once, finds it taken.
fn probe_listen(o: &ZenohOptions) -> Result<(), TransportError> {
    for e in o.listen_endpoints() {
        let Some(addr) = e
            .strip_prefix("tcp/")
            .or_else(|| e.strip_prefix("tls/"))
            .map(|a| a.split(['?', '#']).next().unwrap_or(a))
        else {
            continue;
        };
        if addr.ends_with(":0") {
            continue;
        }
        if let Err(err) = std::net::TcpListener::bind(addr)
            && err.kind() == std::io::ErrorKind::AddrInUse
        {
            return Err(busy_controller(o));
        }
    }
    Ok(())
}

fn busy_controller(o: &ZenohOptions) -> TransportError {
    TransportError::Busy {
        what: format!(
            "another controller already runs on loop `{}` (or another program holds its zenoh \
             endpoint {})",
            o.loop_name,
            o.listen_endpoints().join(", ")
        ),
        reason: format!(
            "stop it, give this loop another name (--loop-name), or move the endpoint \
             ({ENV_LISTEN}, zenoh.listen)"
        ),
    }
}

/// The controller's presence queryable: each query is answered with the key of every plant
/// token the controller sees (none: no reply).
fn answer_presence(
    s: &Session,
    loop_name: &str,
    watch: &Arc<PeerWatch>,
) -> Result<Queryable<()>, TransportError> {
    let key = Keys::presence(loop_name);
    let watch = watch.clone();
    s.declare_queryable(key.clone())
        .callback(move |q| {
            for k in watch.keys() {
                let _ = q.reply(q.key_expr().clone(), k).wait();
            }
        })
        .wait()
        .map_err(|e| setup(format!("zenoh queryable {key}"), e.to_string()))
}

/// Asks the controller's presence queryable for a plant token; the first one named, if any.
fn ask_presence(s: &Session, key: &str) -> Result<Option<String>, TransportError> {
    let replies = s
        .get(key)
        .timeout(RIVAL_QUERY_TIMEOUT)
        .wait()
        .map_err(|e| setup(format!("zenoh query {key}"), e.to_string()))?;
    while let Ok(r) = replies.recv() {
        if let Ok(sample) = r.result() {
            return Ok(Some(
                String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned(),
            ));
        }
    }
    Ok(None)
}

/// Zenoh's open error, as Busy when the controller's endpoint is taken.
fn open_error(
    o: &ZenohOptions,
    side: Side,
    e: &(dyn std::error::Error + Send + Sync),
) -> TransportError {
    let text = e.to_string();
    if side == Side::Controller && (text.contains("in use") || text.contains("AddrInUse")) {
        return busy_controller(o);
    }
    setup(format!("the zenoh session of the {}", side.name()), text)
}

fn put<T: Wire>(p: &Publisher<'static>, v: &T) -> Result<(), TransportError> {
    p.put(as_bytes(v)).wait().map_err(|e| TransportError::Send {
        what: T::NAME,
        reason: e.to_string(),
    })
}

/// The clock exchange's payload: t1, t2, t3.
type Stamps = [u64; 3];

fn stamps_bytes(s: &Stamps) -> [u8; 24] {
    let mut b = [0u8; 24];
    for (i, v) in s.iter().enumerate() {
        b[i * 8..i * 8 + 8].copy_from_slice(&v.to_ne_bytes());
    }
    b
}

fn stamps_from(b: &[u8]) -> Option<Stamps> {
    if b.len() != 24 {
        return None;
    }
    let w = |i: usize| u64::from_ne_bytes(b[i * 8..i * 8 + 8].try_into().unwrap_or([0; 8]));
    Some([w(0), w(1), w(2)])
}

/// The plant's end of a loop over zenoh.
///
/// Field order is drop order: publishers and subscribers before the session ([`Common`]).
pub struct ZenohPlant {
    output: Publisher<'static>,
    descriptor: Publisher<'static>,
    telemetry: Publisher<'static>,
    commands: Arc<Inbox<Command>>,
    hellos: Arc<Inbox<ControllerHello>>,
    _subs: [Subscriber<()>; 3],
    common: Common,
    loop_name: String,
}

impl std::fmt::Debug for ZenohPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohPlant")
            .field("loop", &self.loop_name)
            .field("zid", &self.common.session.zid().to_string())
            .finish()
    }
}

impl ZenohPlant {
    fn open(o: &ZenohOptions) -> Result<Self, TransportError> {
        let common = Common::open(o, Side::Plant)?;
        let output = common.publisher(&common.keys.output, true)?;
        let descriptor = common.publisher(&common.keys.descriptor, false)?;
        let telemetry = common.telemetry_publisher()?;
        let (commands, cmd_sub) =
            common.subscribe::<Command>(&common.keys.command, INBOX_CAPACITY)?;
        let (hellos, hello_sub) = common.subscribe::<ControllerHello>(&common.keys.hello, 16)?;
        // The clock answer: t2 on receipt, t3 just before the put, in zenoh's callback thread.
        let pong = common.publisher(&common.keys.pong, true)?;
        let ping_sub = common
            .session
            .declare_subscriber(common.keys.ping.clone())
            .callback(move |s| {
                let t2 = fuzzloop_rt::clock::monotonic_ns();
                if let Some([t1, ..]) = stamps_from(&s.payload().to_bytes()) {
                    let t3 = fuzzloop_rt::clock::monotonic_ns();
                    let _ = pong.put(stamps_bytes(&[t1, t2, t3]).to_vec()).wait();
                }
            })
            .wait()
            .map_err(|e| setup("zenoh clock subscriber", e.to_string()))?;
        Ok(ZenohPlant {
            output,
            descriptor,
            telemetry,
            commands,
            hellos,
            _subs: [cmd_sub, hello_sub, ping_sub],
            common,
            loop_name: o.loop_name.clone(),
        })
    }

    /// Received payloads of the wrong size (a protocol mismatch), refused.
    pub fn mismatched(&self) -> u64 {
        self.commands.mismatched.load(Ordering::Relaxed)
            + self.hellos.mismatched.load(Ordering::Relaxed)
    }

    /// Commands dropped because the ring was full (the loop did not read them in time).
    pub fn overflowed(&self) -> u64 {
        self.commands.overflowed.load(Ordering::Relaxed)
    }
}

impl PlantTransport for ZenohPlant {
    fn name(&self) -> &'static str {
        NAME
    }

    fn publish_descriptor(&mut self, d: &PlantDescriptor) -> Result<(), TransportError> {
        put(&self.descriptor, d)
    }

    fn refresh(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError> {
        Ok(self.hellos.pop_oldest())
    }

    fn controller_connected(&mut self) -> Result<bool, TransportError> {
        self.output
            .matching_status()
            .wait()
            .map(|m| m.matching())
            .map_err(|e| TransportError::Receive {
                what: "matching status",
                reason: e.to_string(),
            })
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(self.common.peer.present())
    }

    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(Some(self.common.peer.state()))
    }

    #[inline]
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        put(&self.output, y)
    }

    #[inline]
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        Ok(self.commands.pop_oldest())
    }

    fn block_for_command(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.commands.block(timeout);
        Ok(())
    }

    #[inline]
    fn publish_telemetry(&mut self, t: &Telemetry) -> Result<(), TransportError> {
        put(&self.telemetry, t)
    }

    fn peer_clock(&self) -> PeerClock {
        PeerClock::Unknown
    }
}

/// The controller's clock pinger: a helper thread that sends a ping every [`PING_PERIOD`]; the
/// pong callback feeds the estimator, whose best estimate the loop reads from atomics.
struct ClockLink {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    shared: Arc<ClockShared>,
}

#[derive(Default)]
struct ClockShared {
    known: AtomicBool,
    offset_ns: AtomicI64,
    error_ns: AtomicU64,
    estimator: Mutex<OffsetEstimator>,
}

impl ClockShared {
    fn on_pong(&self, b: &[u8]) {
        let t4 = fuzzloop_rt::clock::monotonic_ns();
        let Some([t1, t2, t3]) = stamps_from(b) else {
            return;
        };
        let mut e = self.estimator.lock().unwrap_or_else(|p| p.into_inner());
        if e.add(t1, t2, t3, t4)
            && let PeerClock::Estimated {
                offset_ns,
                error_ns,
            } = e.peer_clock()
        {
            self.offset_ns.store(offset_ns, Ordering::Relaxed);
            self.error_ns.store(error_ns, Ordering::Relaxed);
            self.known.store(true, Ordering::Release);
        }
    }

    fn read(&self) -> PeerClock {
        if !self.known.load(Ordering::Acquire) {
            return PeerClock::Unknown;
        }
        PeerClock::Estimated {
            offset_ns: self.offset_ns.load(Ordering::Relaxed),
            error_ns: self.error_ns.load(Ordering::Relaxed),
        }
    }
}

impl Drop for ClockLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// The controller's end of a loop over zenoh.
///
/// Field order is drop order: the clock thread, publishers and subscribers, then the session.
pub struct ZenohController {
    clock: ClockLink,
    command: Publisher<'static>,
    hello: Publisher<'static>,
    outputs: Arc<Inbox<PlantOutput>>,
    descriptors: Arc<Inbox<PlantDescriptor>>,
    _subs: [Subscriber<()>; 3],
    /// The last hello sent, replayed to a descriptor of the run it answered.
    last_hello: Option<ControllerHello>,
    listen: Vec<String>,
    common: Common,
    loop_name: String,
}

impl std::fmt::Debug for ZenohController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohController")
            .field("loop", &self.loop_name)
            .field("zid", &self.common.session.zid().to_string())
            .finish()
    }
}

impl ZenohController {
    fn open(o: &ZenohOptions) -> Result<Self, TransportError> {
        let common = Common::open(o, Side::Controller)?;
        let command = common.publisher(&common.keys.command, true)?;
        let hello = common.publisher(&common.keys.hello, false)?;
        let (outputs, out_sub) =
            common.subscribe::<PlantOutput>(&common.keys.output, INBOX_CAPACITY)?;
        let (descriptors, d_sub) =
            common.subscribe::<PlantDescriptor>(&common.keys.descriptor, 4)?;
        let shared = Arc::new(ClockShared::default());
        let fill = shared.clone();
        let pong_sub = common
            .session
            .declare_subscriber(common.keys.pong.clone())
            .callback(move |s| fill.on_pong(&s.payload().to_bytes()))
            .wait()
            .map_err(|e| setup("zenoh clock subscriber", e.to_string()))?;
        let ping = common.publisher(&common.keys.ping, true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let halt = stop.clone();
        let thread = std::thread::Builder::new()
            .name("fuzzloop-zenoh-clock".into())
            .spawn(move || {
                let mut sent = 0u32;
                while !halt.load(Ordering::Acquire) {
                    let t1 = fuzzloop_rt::clock::monotonic_ns();
                    let _ = ping.put(stamps_bytes(&[t1, 0, 0]).to_vec()).wait();
                    sent = sent.saturating_add(1);
                    let pause = if sent < PING_FAST {
                        Duration::from_millis(10)
                    } else {
                        PING_PERIOD
                    };
                    std::thread::park_timeout(pause);
                }
            })
            .map_err(|e| setup("the zenoh clock thread", e.to_string()))?;
        Ok(ZenohController {
            clock: ClockLink {
                stop,
                thread: Some(thread),
                shared,
            },
            command,
            hello,
            outputs,
            descriptors,
            _subs: [out_sub, d_sub, pong_sub],
            last_hello: None,
            listen: o.listen_endpoints(),
            common,
            loop_name: o.loop_name.clone(),
        })
    }

    /// Received payloads of the wrong size (a protocol mismatch), refused.
    pub fn mismatched(&self) -> u64 {
        self.outputs.mismatched.load(Ordering::Relaxed)
            + self.descriptors.mismatched.load(Ordering::Relaxed)
    }

    /// Samples dropped because the ring was full.
    pub fn overflowed(&self) -> u64 {
        self.outputs.overflowed.load(Ordering::Relaxed)
    }
}

impl ControllerTransport for ZenohController {
    fn name(&self) -> &'static str {
        NAME
    }

    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError> {
        let d = self.descriptors.pop_newest();
        // A descriptor of the run already answered: its plant did not get the hello (the resend
        // that replaces iceoryx2's history). Answer it again; nothing new for the caller.
        if let (Some(d), Some(h)) = (&d, &self.last_hello)
            && h.run_id == d.run_id
        {
            put(&self.hello, h)?;
            return Ok(None);
        }
        Ok(d)
    }

    fn publish_hello(&mut self, h: &ControllerHello) -> Result<(), TransportError> {
        self.last_hello = Some(*h);
        put(&self.hello, h)
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(self.common.peer.present())
    }

    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(Some(self.common.peer.state()))
    }

    fn describe_absent_plant(&mut self) -> Option<String> {
        Some(format!(
            "over zenoh: no plant's token on loop `{}`; the controller listens on {}",
            self.loop_name,
            self.listen.join(", ")
        ))
    }

    #[inline]
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError> {
        Ok(self.outputs.pop_oldest())
    }

    fn block_for_output(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.outputs.block(timeout);
        Ok(())
    }

    #[inline]
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError> {
        put(&self.command, c)
    }

    fn peer_clock(&self) -> PeerClock {
        self.clock.shared.read()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_are_spread_and_stable() {
        let mut seen = std::collections::BTreeSet::new();
        for i in 0..200 {
            let p = default_port(&format!("loop-{i}"));
            assert!((PORT_LOW..PORT_LOW + PORT_SPAN as u16).contains(&p), "{p}");
            seen.insert(p);
        }
        assert!(seen.len() > 190, "{} distinct of 200", seen.len());
        assert_eq!(default_port("example1"), default_port("example1"));
        let o = ZenohOptions::new("example1");
        let e = format!("tcp/127.0.0.1:{}", default_port("example1"));
        assert_eq!(o.listen_endpoints(), vec![e.clone()]);
        assert_eq!(o.connect_endpoints(), vec![e]);
    }

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let v: Vec<(String, String)> = pairs
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        move |k| v.iter().find(|(n, _)| n == k).map(|(_, x)| x.clone())
    }

    #[test]
    fn the_environment_overrides_the_table_and_bad_values_name_the_variable() {
        let section = ZenohSection {
            listen: Some(vec!["tcp/0.0.0.0:7447".into()]),
            ..Default::default()
        };
        let o = ZenohOptions::from_section("l", &section)
            .with_vars(env(&[
                (ENV_CONNECT, "tcp/10.0.0.2:7447, tls/h:7448"),
                (ENV_MODE, "client"),
                (ENV_LISTEN, ""),
            ]))
            .unwrap();
        assert_eq!(o.listen_endpoints(), vec!["tcp/0.0.0.0:7447".to_string()]);
        assert_eq!(
            o.connect_endpoints(),
            vec!["tcp/10.0.0.2:7447".to_string(), "tls/h:7448".to_string()]
        );
        assert_eq!(o.mode, ZenohMode::Client);
        for (vars, field) in [
            (
                &[(ENV_LISTEN, "tcp/1.2.3.4")][..],
                "FUZZLOOP_ZENOH_LISTEN[0]",
            ),
            (
                &[(ENV_CONNECT, "tcp/a:1,quic/b:2")][..],
                "FUZZLOOP_ZENOH_CONNECT[1]",
            ),
            (&[(ENV_MODE, "router")][..], ENV_MODE),
            (&[(ENV_CONFIG, "/nonexistent/z.json5")][..], ENV_CONFIG),
        ] {
            let e = ZenohOptions::new("l").with_vars(env(vars)).unwrap_err();
            assert_eq!(e.field(), Some(field), "{e}");
        }
    }

    #[test]
    fn the_session_config_has_fuzzloop_s_keys_on_top() {
        let o = ZenohOptions::new("cfg");
        let c = o.zenoh_config(Side::Controller).unwrap();
        let port = default_port("cfg");
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            format!("[\"tcp/127.0.0.1:{port}\"]")
        );
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        let p = o.zenoh_config(Side::Plant).unwrap();
        assert_eq!(p.get_json("listen/endpoints").unwrap(), "[]");
        assert_eq!(
            p.get_json("connect/endpoints").unwrap(),
            format!("[\"tcp/127.0.0.1:{port}\"]")
        );
        assert_eq!(p.get_json("mode").unwrap(), "\"peer\"");
    }

    #[test]
    fn the_example_tls_and_acl_configs_are_accepted_with_fuzzloop_s_keys_on_top() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/zenoh");
        for f in ["tls.json5", "acl.json5"] {
            let path = dir.join(f);
            Config::from_file(&path).unwrap_or_else(|e| panic!("{f}: {e}"));
            let o = ZenohOptions {
                config: Some(path),
                listen: Some(vec!["tls/0.0.0.0:7447".into()]),
                ..ZenohOptions::new("tls")
            };
            let c = o.zenoh_config(Side::Controller).unwrap();
            assert_eq!(
                c.get_json("listen/endpoints").unwrap(),
                "[\"tls/0.0.0.0:7447\"]",
                "{f}"
            );
            assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        }
        let tls = Config::from_file(dir.join("tls.json5")).unwrap();
        assert_eq!(
            tls.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        let acl = Config::from_file(dir.join("acl.json5")).unwrap();
        assert_eq!(acl.get_json("access_control/enabled").unwrap(), "true");
        assert_eq!(
            acl.get_json("access_control/default_permission").unwrap(),
            "\"deny\""
        );
    }

    #[test]
    fn the_key_expressions_are_protocol_md_s() {
        let doc = include_str!("../../../protocol/PROTOCOL.md");
        let table = &doc[doc
            .find("### Key expressions")
            .expect("PROTOCOL.md's key table")..];
        let documented: Vec<String> = table
            .lines()
            .skip_while(|l| !l.starts_with("| `"))
            .take_while(|l| l.starts_with("| `"))
            .filter_map(|l| l.split('`').nth(1).map(|k| k.replace("<loop>", "L")))
            .collect();
        let k = Keys::new("L").unwrap();
        let ours = [
            &k.output,
            &k.command,
            &k.telemetry,
            &k.descriptor,
            &k.hello,
            &k.ping,
            &k.pong,
        ];
        assert_eq!(documented.len(), ours.len(), "{documented:?}");
        for key in ours {
            assert!(
                documented.contains(key),
                "{key} is not in PROTOCOL.md: {documented:?}"
            );
        }
        assert_eq!(Keys::token("L", Side::Plant), "fuzzloop/L/plant");
        assert!(doc.contains("`fuzzloop/<loop>/plant/<zenoh id>`"));
        assert!(doc.contains("`fuzzloop/<loop>/controller/<zenoh id>`"));
        assert_eq!(Keys::presence("L"), "fuzzloop/L/presence/plant");
        assert!(doc.contains("`fuzzloop/<loop>/presence/plant`"));
    }

    #[test]
    fn payloads_of_another_size_are_refused() {
        let y = PlantOutput {
            seq: 3,
            ..Default::default()
        };
        let b = as_bytes(&y);
        assert_eq!(b.len(), 200);
        assert_eq!(from_bytes::<PlantOutput>(b), Some(y));
        assert_eq!(from_bytes::<PlantOutput>(&b[..199]), None);
        assert_eq!(from_bytes::<Command>(b), None);
        assert_eq!(stamps_from(&stamps_bytes(&[1, 2, 3])), Some([1, 2, 3]));
        assert_eq!(stamps_from(&[0; 23]), None);
    }
}
