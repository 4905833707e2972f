//! The iceoryx2 transport: zero-copy shared memory between the two daemons.
//!
//! Each daemon creates one iceoryx2 [`Node`] and opens (or creates) the services of its loop with
//! the names and settings of [`fuzzloop_protocol::services`]; either side may start first. Samples
//! are sent zero-copy: `loan_uninit` a slot in the publisher's shared-memory pool,
//! `write_payload` the `#[repr(C)]` value into it, `send` its offset to the subscribers. A
//! receive copies the (≤ 424-byte) payload out and returns the slot at once. The per-tick
//! samples (y and v) are written into a slot loaned ahead of time, in the node's idle time
//! (`idle`), so that the loan is off the path between the sender's `t_pub_ns` stamp and the
//! delivery.
//!
//! | service                      | plant ([`Iceoryx2Plant`])  | controller ([`Iceoryx2Controller`]) |
//! |------------------------------|----------------------------|-------------------------------------|
//! | `fuzzloop/<loop>/descriptor` | publisher                  | subscriber                          |
//! | `fuzzloop/<loop>/hello`      | subscriber                 | publisher                           |
//! | `fuzzloop/<loop>/plant-output` | publisher                | subscriber                          |
//! | `fuzzloop/<loop>/command`    | subscriber                 | publisher                           |
//! | `fuzzloop/<loop>/telemetry`  | publisher                  | —                                   |
//! | `fuzzloop/<loop>/plant-output-event` | notifier           | listener (only with `blocking`)     |
//! | `fuzzloop/<loop>/command-event` | listener (only with `blocking`) | notifier                   |
//!
//! **Handshake services first** (protocol v2, PROTOCOL.md §3). Each end opens `descriptor` and
//! `hello` and creates its port there first ([`Iceoryx2Plant::open_handshake`],
//! [`Iceoryx2Controller::open_handshake`]), then the services whose types do not change with the
//! version. `plant-output`, whose payload does, is opened at start only when it already exists
//! with this version's type (to check its settings); otherwise, and for its port, it waits for
//! [`open_data`](crate::PlantTransport::open_data), which the handshake calls once it accepted.
//! So a peer of protocol v1, which holds `plant-output` with `fuzzloop/PlantOutput`, is refused
//! with the one version line on both sides, not with iceoryx2's `IncompatibleTypes`.
//!
//! Every publish is followed by a `notify` on the matching event service. A notifier without a
//! connected listener does no system call, so the event costs nothing unless the peer waits with
//! `blocking` — and only then does the peer create its listener ([`Iceoryx2Options::listen`]).
//!
//! **Why a listener's `timed_wait` and not a `WaitSet`.** iceoryx2 0.10's
//! `WaitSet::wait_and_process_once_with_timeout` collects the triggered file descriptors into a
//! fresh `Vec` on every wake-up, which would allocate on every tick; a `WaitSetGuard` also
//! borrows both the WaitSet and the listener, which a struct cannot hold alongside them. The
//! listener's own `timed_wait` is the same event primitive (it blocks on the listener's
//! file descriptor until a notification or the timeout), allocates nothing, and drains the
//! pending notifications.
//!
//! **Allocation.** Receives, waits and notifies allocate nothing. Every send allocates once,
//! inside iceoryx2 0.10: `loan_uninit` puts the loaned chunk's shared state in an `Rc` (48 bytes),
//! and 0.10 has no publish path without a loan. That is a small block from the thread's malloc
//! cache, no system call (locked too, with `mlockall`); `tests/iceoryx2_no_alloc.rs` pins it down.
//!
//! **Signals.** The node is created with `SignalHandlingMode::Disabled`, so iceoryx2 installs no
//! SIGINT/SIGTERM handlers of its own: fuzzloop's `Shutdown` owns them.
//!
//! **Isolation.** Two loops with different names never meet (the service names differ). Tests and
//! side-by-side runs can also move all iceoryx2 files: [`Iceoryx2Options::prefix`] is iceoryx2's
//! `global.prefix` (the `/dev/shm` file prefix) and [`Iceoryx2Options::root`] its
//! `global.root-path`. The daemons read them from the environment variables [`ENV_PREFIX`] and
//! [`ENV_ROOT`] ([`Iceoryx2Options::from_env`]); unset, each OS user has a domain of their own,
//! `fuzzloop_u<uid>_` and `/tmp/fuzzloop-<uid>/` (issue 14), and every node is created through
//! [`crate::domain::create_node`], which refuses a domain another user can write to.
//!
//! **A second plant or controller** on a loop is refused when it creates its first publisher
//! (`max_publishers = 1`): [`TransportError::Busy`] names the loop and the pid of the process that
//! holds it. A holder found dead is cleaned up and the creation tried once more.
//!
//! **A service created by someone else with other settings** (issue 14). iceoryx2 checks an
//! opener's settings only as lower bounds, so a process that creates `command` first with
//! `max_publishers = 2` would let a second controller publish. After opening each service, every
//! end (and the peer monitor, and `run`'s telemetry recorder) compares its static config with
//! PROTOCOL.md §2 for *equality* ([`pubsub_settings_differ`], [`event_settings_differ`]) and
//! refuses with [`TransportError::OtherSettings`], naming the service and the setting. That is
//! done once, at open: nothing of it is on the loop's path.
//!
//! **Dead or only slow** (issue 6). Each end runs a small helper thread with an iceoryx2 node of
//! its own that opens the one service whose publisher is the peer (`command` for the plant,
//! `plant-output` for the controller). When a watchdog trips, the loop thread asks it
//! ([`PlantTransport::ask_peer_state`]) and polls for the answer later: the helper looks up the
//! node that holds the peer's publisher, asks iceoryx2 whether its process is alive (its monitor
//! token) and, if it is dead, removes its stale resources (`try_cleanup_dead_nodes`). That reads
//! node files and takes 1–10 ms here, so it never runs on the loop thread. The helper leaves the
//! loop's core and the real-time scheduler to the loop thread.
//!
//! **Clean stop.** Dropping the transport drops the ports, then the services, then the node;
//! iceoryx2 then removes the node's files and, when the last node of a service leaves, the
//! service's. Only iceoryx2's tiny per-prefix `..._node.0_10_0.global_mgmt` file stays in
//! `/dev/shm` (iceoryx2 keeps it for the next node of that prefix).

use std::fmt::Debug;
use std::time::Duration;

use fuzzloop_protocol::services::{self, EVENT_SAMPLE_PUBLISHED, PubSubSettings};
use fuzzloop_protocol::{
    Command, ControllerHello, PlantDescriptor, PlantOutput, ServiceNames, Telemetry,
};
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::{ControllerTransport, PeerState, PlantTransport, TransportError};

/// The environment variable the daemons read for [`Iceoryx2Options::prefix`].
pub const ENV_PREFIX: &str = "FUZZLOOP_IOX_PREFIX";
/// The environment variable the daemons read for [`Iceoryx2Options::root`].
pub const ENV_ROOT: &str = "FUZZLOOP_IOX_ROOT";

/// The iceoryx2 service variant fuzzloop uses (inter-process).
pub type Svc = ipc::Service;
/// An opened publish-subscribe service of payload `T`.
pub type PubSub<T> = publish_subscribe::PortFactory<Svc, T, ()>;

/// Where and how to open a loop's iceoryx2 services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Iceoryx2Options {
    /// The loop name (`loop.name`); the service names derive from it.
    pub loop_name: String,
    /// iceoryx2's `global.prefix`, the prefix of its files in `/dev/shm` (default: this OS
    /// user's `fuzzloop_u<uid>_`).
    pub prefix: Option<String>,
    /// iceoryx2's `global.root-path`, where it keeps node and service descriptions (default: this
    /// OS user's `/tmp/fuzzloop-<uid>/`). A missing final `/` is added.
    pub root: Option<String>,
    /// Create the event listener for the `blocking` wait (the peer's notifications then reach
    /// this side). Leave it off for `spin` and `predict`: a listener makes the peer's every
    /// `notify` a system call.
    pub listen: bool,
}

impl Iceoryx2Options {
    /// The default iceoryx2 files, loop `loop_name`, no listener.
    pub fn new(loop_name: &str) -> Self {
        Iceoryx2Options {
            loop_name: loop_name.to_owned(),
            prefix: None,
            root: None,
            listen: false,
        }
    }

    /// As [`new`](Self::new), with the prefix and root taken from [`ENV_PREFIX`] and [`ENV_ROOT`]
    /// when they are set and not empty.
    pub fn from_env(loop_name: &str) -> Self {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Iceoryx2Options {
            prefix: var(ENV_PREFIX),
            root: var(ENV_ROOT),
            ..Self::new(loop_name)
        }
    }

    /// Builder: create the event listener (for the `blocking` wait).
    pub fn listening(mut self, listen: bool) -> Self {
        self.listen = listen;
        self
    }

    /// The prefix in force: [`prefix`](Self::prefix), else this OS user's default
    /// `fuzzloop_u<uid>_` (PROTOCOL.md §2).
    pub fn effective_prefix(&self) -> String {
        self.prefix
            .clone()
            .unwrap_or_else(|| services::default_iox_prefix(crate::domain::euid()))
    }

    /// The root path in force, ending with `/`: [`root`](Self::root), else this OS user's
    /// default `/tmp/fuzzloop-<uid>/` (PROTOCOL.md §2).
    pub fn effective_root(&self) -> String {
        let mut r = self
            .root
            .clone()
            .unwrap_or_else(|| services::default_iox_root(crate::domain::euid()));
        if !r.ends_with('/') {
            r.push('/');
        }
        r
    }

    /// The iceoryx2 config: defaults (no config file is read), with the prefix and root in
    /// force ([`effective_prefix`](Self::effective_prefix), [`effective_root`](Self::effective_root)).
    pub fn config(&self) -> Result<Config, TransportError> {
        let mut config = Config::default();
        let p = self.effective_prefix();
        config.global.prefix = FileName::new(p.as_bytes()).map_err(|e| {
            setup(
                format!("iceoryx2 prefix {p:?}"),
                format!("{e:?} (a file-name fragment, e.g. `fzl_test_`)"),
            )
        })?;
        let r = self.effective_root();
        let path = Path::new(r.as_bytes())
            .map_err(|e| setup(format!("iceoryx2 root path {r:?}"), format!("{e:?}")))?;
        config.global.set_root_path(&path);
        Ok(config)
    }

    /// Creates the iceoryx2 node `name` in this domain, after checking that the domain is this
    /// OS user's own ([`crate::domain::create_node`]): the one way fuzzloop makes a node.
    pub fn create_node(&self, name: &str) -> Result<Node<Svc>, TransportError> {
        crate::domain::create_node(&self.config()?, name)
    }

    fn node(&self, name: &str) -> Result<Node<Svc>, TransportError> {
        self.create_node(name)
    }
}

fn setup(what: impl Into<String>, reason: impl Into<String>) -> TransportError {
    TransportError::Setup {
        what: what.into(),
        reason: reason.into(),
    }
}

/// How often an `open_or_create` is tried: two daemons starting together may meet a service
/// that the other is still creating (`SystemInFlux`, "hangs in creation").
const OPEN_ATTEMPTS: u32 = 10;
/// The pause between two attempts.
const OPEN_RETRY: Duration = Duration::from_millis(20);

/// Tries `open` up to [`OPEN_ATTEMPTS`] times; returns the last error.
fn retry<V, E>(mut open: impl FnMut() -> Result<V, E>) -> Result<V, E> {
    let mut attempt = 1;
    loop {
        match open() {
            Ok(v) => return Ok(v),
            Err(e) if attempt >= OPEN_ATTEMPTS => return Err(e),
            Err(_) => {
                attempt += 1;
                std::thread::sleep(OPEN_RETRY);
            }
        }
    }
}

/// Opens (or creates) the publish-subscribe service `name` with `settings`, then checks that
/// its static config is exactly `settings` ([`pubsub_settings_differ`]): a service another
/// process created first with other values is refused with [`TransportError::OtherSettings`].
/// The one way fuzzloop opens a publish-subscribe service (`run`'s recorder uses it too).
pub fn pubsub<T>(
    node: &Node<Svc>,
    name: &ServiceName,
    settings: &PubSubSettings,
) -> Result<PubSub<T>, TransportError>
where
    T: Debug + ZeroCopySend + 'static,
{
    let svc = open_pubsub::<T>(node, name, settings)?;
    match pubsub_settings_differ(svc.static_config(), settings) {
        Some(d) => Err(other_settings(name, d)),
        None => Ok(svc),
    }
}

/// Opens (or creates) `name` with `settings`; iceoryx2's refusals explained.
fn open_pubsub<T>(
    node: &Node<Svc>,
    name: &ServiceName,
    settings: &PubSubSettings,
) -> Result<PubSub<T>, TransportError>
where
    T: Debug + ZeroCopySend + 'static,
{
    retry(|| {
        settings
            .apply(node.service_builder(name).publish_subscribe::<T>())
            .open_or_create()
    })
    .map_err(|e| {
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
        };
        let permissions = matches!(
            e,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::InsufficientPermissions,
            )
        );
        let hint = match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::InsufficientPermissions,
            ) => {
                "another OS user's loop holds this name: iceoryx2 keeps a loop's shared memory \
                 and files owner-only (docs/faults.md, Permissions); use another loop name, or \
                 your own FUZZLOOP_IOX_ROOT and FUZZLOOP_IOX_PREFIX"
            }
            _ => {
                "a peer of another protocol version, or with other service settings, holds it; \
                 or stale files of a killed process: see PROTOCOL.md"
            }
        };
        // What differs, read from the existing service's static config where it can be.
        let differs = if permissions {
            String::new()
        } else {
            existing_payload_differs::<T>(node, name)
                .map(|d| format!("; {d}"))
                .unwrap_or_default()
        };
        setup(
            format!("service {}", name.as_str()),
            format!("{e:?}{differs} ({hint})"),
        )
    })
}

/// Opens the publish-subscribe service `name` only if it exists with this payload type, and
/// checks its settings as [`pubsub`] does: `None` when it does not exist yet, or exists with
/// another payload type (a peer of another protocol version: left alone until the handshake has
/// read the version, PROTOCOL.md §3). Creates nothing.
fn pubsub_if_exists<T>(
    node: &Node<Svc>,
    name: &ServiceName,
    settings: &PubSubSettings,
) -> Result<Option<PubSub<T>>, TransportError>
where
    T: Debug + ZeroCopySend + 'static,
{
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
    let mut attempt = 1;
    let svc = loop {
        match settings
            .apply(node.service_builder(name).publish_subscribe::<T>())
            .open()
        {
            Ok(svc) => break svc,
            Err(E::DoesNotExist | E::IncompatibleTypes) => return Ok(None),
            // Being created or removed right now, or refused: the full open says why.
            Err(_) if attempt < OPEN_ATTEMPTS => {
                attempt += 1;
                std::thread::sleep(OPEN_RETRY);
            }
            Err(_) => return pubsub::<T>(node, name, settings).map(Some),
        }
    };
    match pubsub_settings_differ(svc.static_config(), settings) {
        Some(d) => Err(other_settings(name, d)),
        None => Ok(Some(svc)),
    }
}

/// The first setting of a publish-subscribe service's static config that is not exactly
/// `settings` (PROTOCOL.md §2), as `allows 2 publishers; fuzzloop needs exactly 1`. Equality,
/// not iceoryx2's lower bounds: a creator's larger limits would let a second publisher in, or
/// deliver more (or older) samples than the protocol says. `subscriber_max_borrowed_samples`
/// is not a protocol setting (every participant leaves iceoryx2's default, which an iceoryx2
/// config file may change): it sizes the pool only, and is not compared.
pub fn pubsub_settings_differ(
    c: &iceoryx2::service::static_config::publish_subscribe::StaticConfig,
    settings: &PubSubSettings,
) -> Option<String> {
    let counts = [
        ("publishers", c.max_publishers(), settings.max_publishers),
        ("subscribers", c.max_subscribers(), settings.max_subscribers),
        ("nodes", c.max_nodes(), settings.max_nodes),
    ];
    if let Some((what, theirs, ours)) = counts.iter().find(|(_, t, o)| t != o) {
        return Some(format!(
            "allows {theirs} {what}; fuzzloop needs exactly {ours}"
        ));
    }
    let sizes = [
        (
            "a subscriber buffer",
            c.subscriber_max_buffer_size(),
            settings.subscriber_max_buffer_size,
        ),
        ("a history", c.history_size(), settings.history_size),
    ];
    if let Some((what, theirs, ours)) = sizes.iter().find(|(_, t, o)| t != o) {
        return Some(format!(
            "has {what} of {theirs} samples; fuzzloop needs exactly {ours}"
        ));
    }
    if c.has_safe_overflow() != settings.enable_safe_overflow {
        let on = |b: bool| if b { "on" } else { "off" };
        return Some(format!(
            "has safe overflow {}; fuzzloop needs it {}",
            on(c.has_safe_overflow()),
            on(settings.enable_safe_overflow)
        ));
    }
    None
}

/// As [`pubsub_settings_differ`], for an event service: its notifiers, listeners, nodes and
/// largest event id must equal `settings`, and it must have no deadline and no notifier
/// created/dropped/dead events (PROTOCOL.md §2 leaves them unset; iceoryx2 compares them only
/// when the opener sets them).
pub fn event_settings_differ(
    c: &iceoryx2::service::static_config::event::StaticConfig,
    settings: &services::EventSettings,
) -> Option<String> {
    let counts = [
        ("notifiers", c.max_notifiers(), settings.max_notifiers),
        ("listeners", c.max_listeners(), settings.max_listeners),
        ("nodes", c.max_nodes(), settings.max_nodes),
    ];
    if let Some((what, theirs, ours)) = counts.iter().find(|(_, t, o)| t != o) {
        return Some(format!(
            "allows {theirs} {what}; fuzzloop needs exactly {ours}"
        ));
    }
    if c.event_id_max_value() != settings.event_id_max_value {
        return Some(format!(
            "allows event ids up to {}; fuzzloop needs exactly {}",
            c.event_id_max_value(),
            settings.event_id_max_value
        ));
    }
    if let Some(d) = c.deadline() {
        return Some(format!("has a deadline of {d:?}; fuzzloop needs none"));
    }
    let events = [
        ("notifier-created", c.notifier_created_event()),
        ("notifier-dropped", c.notifier_dropped_event()),
        ("notifier-dead", c.notifier_dead_event()),
    ];
    if let Some((what, Some(id))) = events.iter().find(|(_, e)| e.is_some()) {
        return Some(format!(
            "sends a {what} event (id {}); fuzzloop needs none",
            id.as_value()
        ));
    }
    None
}

fn other_settings(name: &ServiceName, setting: String) -> TransportError {
    TransportError::OtherSettings {
        service: name.as_str().to_string(),
        setting,
    }
}

/// How the payload type of the existing service `name` differs from `T` (its type name, size
/// or alignment), read from the service's static config; `None` when there is no such service,
/// it cannot be read, or the payloads agree (then a setting differs).
fn existing_payload_differs<T>(node: &Node<Svc>, name: &ServiceName) -> Option<String>
where
    T: Debug + ZeroCopySend + 'static,
{
    use iceoryx2::service::Service;
    use iceoryx2::service::messaging_pattern::MessagingPattern;
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Static;
    let details = Svc::details(name, node.config(), MessagingPattern::PublishSubscribe).ok()??;
    let Static::PublishSubscribe(ps) = details.static_details.messaging_pattern() else {
        return None;
    };
    let theirs = &ps.message_type_details().payload;
    let ours = TypeDetail::new::<T>(TypeVariant::FixedSize);
    let mut d = Vec::new();
    if theirs.type_name() != ours.type_name() {
        d.push(format!(
            "the existing service carries `{}`, this daemon `{}`",
            theirs.type_name(),
            ours.type_name()
        ));
    }
    if theirs.size() != ours.size() {
        d.push(format!(
            "its payload is {} bytes, this daemon's {} bytes",
            theirs.size(),
            ours.size()
        ));
    }
    if theirs.alignment() != ours.alignment() {
        d.push(format!(
            "its payload is aligned to {}, this daemon's to {}",
            theirs.alignment(),
            ours.alignment()
        ));
    }
    if d.is_empty() {
        Some(
            "the payload types agree (name, size, alignment), so a service setting differs \
             (history, buffer, subscribers, publishers)"
                .to_string(),
        )
    } else {
        Some(d.join("; "))
    }
}

/// Opens (or creates) the event service `name` with `settings` and checks its static config
/// ([`event_settings_differ`]), as [`pubsub`] does.
fn event_service(
    node: &Node<Svc>,
    name: &ServiceName,
    settings: &services::EventSettings,
) -> Result<event::PortFactory<Svc>, TransportError> {
    let svc = retry(|| {
        settings
            .apply(node.service_builder(name).event())
            .open_or_create()
    })
    .map_err(|e| setup(format!("service {}", name.as_str()), format!("{e:?}")))?;
    match event_settings_differ(svc.static_config(), settings) {
        Some(d) => Err(other_settings(name, d)),
        None => Ok(svc),
    }
}

/// The state of the node that holds the publisher of `svc` — the peer, for the side that
/// subscribes — from iceoryx2's dead-node detection (its monitor token). A dead publisher node's
/// stale resources are removed (`try_cleanup_dead_nodes`). Reads the service's node files and
/// allocates: call it when a watchdog trips, never per tick.
fn publisher_state<T: Debug + ZeroCopySend + 'static>(
    svc: &PubSub<T>,
) -> Result<PeerState, TransportError> {
    use iceoryx2::node::{NodeDetails, NodeState, NodeView};
    let mut ids = Vec::new();
    svc.dynamic_config().list_publishers(|p| {
        ids.push(p.node_id);
        CallbackProgression::Continue
    });
    if ids.is_empty() {
        return Ok(PeerState::Gone);
    }
    let pid = |d: &Option<NodeDetails>| d.as_ref().map(|d| d.process_id().value() as u32);
    let (mut dead, mut alive, mut unknown) = (None, None, false);
    svc.nodes(|state| {
        if ids.contains(state.node_id()) {
            match &state {
                NodeState::Dead(v) => dead = Some(pid(v.details())),
                NodeState::Alive(v) => alive = Some(pid(v.details())),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => unknown = true,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Receive {
        what: "the node list",
        reason: format!("{e:?}"),
    })?;
    if let Some(pid) = dead {
        let c = svc.try_cleanup_dead_nodes();
        return Ok(PeerState::Dead {
            pid,
            cleaned: c.cleanups > 0,
        });
    }
    Ok(match (alive, unknown) {
        (Some(pid), _) => PeerState::Alive { pid },
        (None, true) => PeerState::Unknown,
        (None, false) => PeerState::Gone,
    })
}

/// ` (pid N)`, or nothing without one.
fn pid_text(pid: Option<u32>) -> String {
    pid.map(|p| format!(" (pid {p})")).unwrap_or_default()
}

/// Lets the calling thread run on every core but its parent's, under the normal scheduler: a
/// helper thread spawned by the pinned (maybe SCHED_FIFO) loop thread inherits both, and must not
/// take the loop's core when it works.
fn unpin_this_thread() {
    let all = fuzzloop_rt::affinity::available_cores();
    // SAFETY: plain libc calls on the calling thread (pid 0) with a zero-initialised cpu_set_t of
    // the right size; failures leave the thread as it was.
    unsafe {
        let mut now: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let have_now = libc::sched_getaffinity(0, size, &mut now) == 0;
        let mut any = false;
        for &c in &all {
            if !(have_now && libc::CPU_ISSET(c, &now)) {
                libc::CPU_SET(c, &mut set);
                any = true;
            }
        }
        if !any {
            for &c in &all {
                libc::CPU_SET(c, &mut set);
                any = true;
            }
        }
        if any {
            libc::sched_setaffinity(0, size, &set);
        }
        let normal = libc::sched_param { sched_priority: 0 };
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &normal);
    }
}

/// Answers "is the peer dead or only slow?" off the loop thread: a helper thread with an
/// iceoryx2 node of its own, which opens the one service whose publisher is the peer and runs
/// [`publisher_state`] when asked (a few milliseconds: it reads node files and removes a dead
/// peer's resources). The loop thread asks and polls through two one-slot channels, which
/// neither block nor allocate. Dropping it ends the thread, which drops its port and node.
struct PeerMonitor {
    ask: Option<std::sync::mpsc::SyncSender<()>>,
    answer: std::sync::mpsc::Receiver<PeerState>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PeerMonitor {
    fn spawn<T: Debug + ZeroCopySend + 'static>(
        opts: &Iceoryx2Options,
        service: &ServiceName,
        settings: PubSubSettings,
        role: &'static str,
    ) -> Result<Self, TransportError> {
        use std::sync::mpsc::sync_channel;
        let (ask_tx, ask_rx) = sync_channel::<()>(1);
        let (answer_tx, answer_rx) = sync_channel::<PeerState>(1);
        let (ready_tx, ready_rx) = sync_channel::<Result<(), TransportError>>(1);
        let opts = opts.clone();
        let service = *service;
        let thread = std::thread::Builder::new()
            .name(format!("{role}-peer"))
            .spawn(move || {
                unpin_this_thread();
                let node = match opts.node(&format!("fuzzloop-{role}-monitor")) {
                    Ok(n) => n,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let svc = match pubsub::<T>(&node, &service, &settings) {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok(()));
                while ask_rx.recv().is_ok() {
                    let state = publisher_state(&svc).unwrap_or(PeerState::Unknown);
                    if answer_tx.send(state).is_err() {
                        break;
                    }
                }
                drop(svc);
                drop(node);
            })
            .map_err(|e| setup("the peer monitor thread", e.to_string()))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(PeerMonitor {
                ask: Some(ask_tx),
                answer: answer_rx,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                Err(setup("the peer monitor thread", "it ended at start"))
            }
        }
    }

    fn ask(&mut self) {
        if let Some(a) = &self.ask {
            // Full: a question is already pending; it will be answered.
            let _ = a.try_send(());
        }
    }

    fn poll(&mut self) -> Option<PeerState> {
        self.answer.try_recv().ok()
    }
}

impl Drop for PeerMonitor {
    fn drop(&mut self) {
        // Closing the question channel ends the thread (after an answer in progress).
        self.ask.take();
        while self.answer.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Creates the one publisher of `svc`. A second plant or controller on a loop is refused here
/// with [`TransportError::Busy`], naming the loop and the process that holds it; a holder that
/// is dead is cleaned up and the creation tried once more.
fn publisher<T: Debug + ZeroCopySend + 'static>(
    svc: &PubSub<T>,
    name: &ServiceName,
    who: &str,
) -> Result<Publisher<Svc, T, ()>, TransportError> {
    use iceoryx2::port::publisher::PublisherCreateError;
    let mut cleaned = false;
    loop {
        match svc.publisher_builder().create() {
            Ok(p) => return Ok(p),
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                let holder = publisher_state(svc).unwrap_or(PeerState::Unknown);
                if matches!(holder, PeerState::Dead { .. }) && !cleaned {
                    cleaned = true;
                    continue;
                }
                // `fuzzloop/<loop>/<what>`
                let loop_name = name.as_str().split('/').nth(1).unwrap_or("?");
                let pid = match holder {
                    PeerState::Alive { pid: Some(p) } | PeerState::Dead { pid: Some(p), .. } => {
                        format!(" (pid {p})")
                    }
                    _ => String::new(),
                };
                return Err(TransportError::Busy {
                    what: format!("another {who} already runs on loop `{loop_name}`{pid}"),
                    reason: format!(
                        "{} has its one publisher; stop that {who}, or give this loop another \
                         name (--loop-name)",
                        name.as_str()
                    ),
                });
            }
            Err(e) => {
                return Err(setup(
                    format!("publisher on {}", name.as_str()),
                    e.to_string(),
                ));
            }
        }
    }
}

fn subscriber<T: Debug + ZeroCopySend + 'static>(
    svc: &PubSub<T>,
    name: &ServiceName,
) -> Result<Subscriber<Svc, T, ()>, TransportError> {
    svc.subscriber_builder()
        .create()
        .map_err(|e| setup(format!("subscriber on {}", name.as_str()), e.to_string()))
}

fn notifier(
    svc: &event::PortFactory<Svc>,
    name: &ServiceName,
) -> Result<Notifier<Svc>, TransportError> {
    svc.notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_PUBLISHED))
        .create()
        .map_err(|e| setup(format!("notifier on {}", name.as_str()), e.to_string()))
}

fn listener(
    svc: &event::PortFactory<Svc>,
    name: &ServiceName,
) -> Result<Listener<Svc>, TransportError> {
    svc.listener_builder().create().map_err(|e| {
        setup(
            format!("listener on {}", name.as_str()),
            format!(
                "{e} (iceoryx2 keeps its event sockets under its root path, and a Unix socket \
                 path has at most 108 bytes: a long {ENV_ROOT} or loop name can exceed it)"
            ),
        )
    })
}

/// A slot loaned from a publisher's shared-memory pool ahead of time.
type Slot<T> = SampleMutUninit<Svc, core::mem::MaybeUninit<T>, ()>;

/// Writes `value` into the slot loaned ahead of time by [`preload`] (or a fresh loan) and sends
/// it. The loan — a pool allocation and, in iceoryx2 0.10, a small heap block — thereby happens
/// in the node's idle time, not between the caller's `t_pub_ns` stamp and the send: on a VM whose
/// vCPU slept since the last tick, a cold loan costs microseconds.
#[inline]
fn send_preloaned<T: Debug + ZeroCopySend + Copy + 'static>(
    p: &Publisher<Svc, T, ()>,
    slot: &mut Option<Slot<T>>,
    value: T,
    what: &'static str,
) -> Result<(), TransportError> {
    let s = match slot.take() {
        Some(s) => s,
        None => p.loan_uninit().map_err(|e| TransportError::Send {
            what,
            reason: format!("loan: {e:?}"),
        })?,
    };
    s.write_payload(value)
        .send()
        .map(|_| ())
        .map_err(|e| TransportError::Send {
            what,
            reason: format!("{e:?}"),
        })
}

/// Loans the slot of the next send, if it is not loaned yet. A failed loan is not an error here:
/// the send loans again and reports it.
fn preload<T: Debug + ZeroCopySend + Copy + 'static>(
    p: &Publisher<Svc, T, ()>,
    slot: &mut Option<Slot<T>>,
) {
    if slot.is_none() {
        *slot = p.loan_uninit().ok();
    }
}

/// Loans a slot, writes `value` into it and sends it (the zero-copy path).
#[inline]
fn send<T: Debug + ZeroCopySend + Copy + 'static>(
    p: &Publisher<Svc, T, ()>,
    value: T,
    what: &'static str,
) -> Result<(), TransportError> {
    let slot = p.loan_uninit().map_err(|e| TransportError::Send {
        what,
        reason: format!("loan: {e:?}"),
    })?;
    slot.write_payload(value)
        .send()
        .map(|_| ())
        .map_err(|e| TransportError::Send {
            what,
            reason: format!("{e:?}"),
        })
}

/// Takes the next queued sample, copying it out of shared memory and releasing the slot.
#[inline]
fn take<T: Debug + ZeroCopySend + Copy + 'static>(
    s: &Subscriber<Svc, T, ()>,
    what: &'static str,
) -> Result<Option<T>, TransportError> {
    match s.receive() {
        Ok(Some(sample)) => Ok(Some(*sample.payload())),
        Ok(None) => Ok(None),
        Err(e) => Err(TransportError::Receive {
            what,
            reason: format!("{e:?}"),
        }),
    }
}

/// Takes the newest queued sample, dropping older ones.
fn take_newest<T: Debug + ZeroCopySend + Copy + 'static>(
    s: &Subscriber<Svc, T, ()>,
    what: &'static str,
) -> Result<Option<T>, TransportError> {
    let mut newest = None;
    while let Some(v) = take(s, what)? {
        newest = Some(v);
    }
    Ok(newest)
}

#[inline]
fn notify(n: &Notifier<Svc>, what: &'static str) -> Result<(), TransportError> {
    n.notify().map(|_| ()).map_err(|e| TransportError::Send {
        what,
        reason: format!("notify: {e:?}"),
    })
}

fn block(
    l: Option<&Listener<Svc>>,
    timeout: Duration,
    what: &'static str,
) -> Result<(), TransportError> {
    match l {
        Some(l) => l
            .timed_wait(|_| {}, timeout)
            .map(|_| ())
            .map_err(|e| TransportError::Wait {
                what,
                reason: format!("{e:?}"),
            }),
        None => {
            // No listener was asked for (not `blocking`): a short sleep keeps the call honest.
            std::thread::sleep(timeout.min(Duration::from_micros(50)));
            Ok(())
        }
    }
}

/// The node and the services both ends of a loop open (the plant adds telemetry): the
/// handshake's descriptor and hello first, then the data services and their events, by
/// [`ServiceNames`]. `plant-output`, whose payload type changes with the protocol version, is
/// opened at start only when it exists with this version's type; else
/// [`open_output`](Self::open_output) opens or creates it once the handshake accepted.
/// Field order is drop order: the services, then the node.
struct LoopServices {
    output: Option<PubSub<PlantOutput>>,
    command: PubSub<Command>,
    descriptor: PubSub<PlantDescriptor>,
    hello: PubSub<ControllerHello>,
    output_event: event::PortFactory<Svc>,
    command_event: event::PortFactory<Svc>,
    names: ServiceNames,
    node: Node<Svc>,
}

impl LoopServices {
    /// Creates the node `node_name` and opens (or creates) the loop's services, the handshake's
    /// first (see the type's docs).
    fn open(opts: &Iceoryx2Options, node_name: &str) -> Result<Self, TransportError> {
        let names = ServiceNames::new(&opts.loop_name)?;
        let node = opts.node(node_name)?;
        let descriptor =
            pubsub::<PlantDescriptor>(&node, names.descriptor(), &services::DESCRIPTOR)?;
        let hello = pubsub::<ControllerHello>(&node, names.hello(), &services::HELLO)?;
        Ok(LoopServices {
            output: pubsub_if_exists::<PlantOutput>(
                &node,
                names.plant_output(),
                &services::PLANT_OUTPUT,
            )?,
            command: pubsub::<Command>(&node, names.command(), &services::COMMAND)?,
            descriptor,
            hello,
            output_event: event_service(
                &node,
                names.plant_output_event(),
                &services::PLANT_OUTPUT_EVENT,
            )?,
            command_event: event_service(&node, names.command_event(), &services::COMMAND_EVENT)?,
            names,
            node,
        })
    }

    /// `plant-output`, opened (or created) now if it was not at start.
    fn open_output(&mut self) -> Result<&PubSub<PlantOutput>, TransportError> {
        let output = match self.output.take() {
            Some(o) => o,
            None => pubsub::<PlantOutput>(
                &self.node,
                self.names.plant_output(),
                &services::PLANT_OUTPUT,
            )?,
        };
        Ok(self.output.insert(output))
    }
}

/// The error of a data call before [`PlantTransport::open_data`] (a caller's bug).
fn not_open(what: &'static str) -> TransportError {
    TransportError::Send {
        what,
        reason: "plant-output is not open yet (open_data after the handshake)".into(),
    }
}

/// The plant's end of a loop over iceoryx2.
///
/// Field order is drop order: ports, then services, then the node.
pub struct Iceoryx2Plant {
    monitor: PeerMonitor,
    output_slot: Option<Slot<PlantOutput>>,
    descriptor_pub: Publisher<Svc, PlantDescriptor, ()>,
    hello_sub: Subscriber<Svc, ControllerHello, ()>,
    output_pub: Option<Publisher<Svc, PlantOutput, ()>>,
    command_sub: Subscriber<Svc, Command, ()>,
    telemetry_pub: Publisher<Svc, Telemetry, ()>,
    output_notifier: Notifier<Svc>,
    command_listener: Option<Listener<Svc>>,
    _telemetry_svc: PubSub<Telemetry>,
    svc: LoopServices,
}

impl Debug for Iceoryx2Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Iceoryx2Plant")
            .field("loop", &self.svc.names.loop_name())
            .field("listening", &self.command_listener.is_some())
            .finish()
    }
}

impl Iceoryx2Plant {
    /// Creates the plant's node and every service and port of the loop, `plant-output` too (for
    /// tests and tools that do the handshake by hand: [`open_handshake`](Self::open_handshake)
    /// and [`open_data`](PlantTransport::open_data)). Fails with [`TransportError::Busy`] when
    /// another plant runs on this loop.
    pub fn open(opts: &Iceoryx2Options) -> Result<Self, TransportError> {
        let mut p = Self::open_handshake(opts)?;
        p.open_data()?;
        Ok(p)
    }

    /// Creates the plant's node, its handshake ports first, and every other port but the
    /// `plant-output` publisher, which [`open_data`](PlantTransport::open_data) creates once a
    /// controller accepted (PROTOCOL.md §3). Fails with [`TransportError::Busy`] when another
    /// plant runs on this loop.
    pub fn open_handshake(opts: &Iceoryx2Options) -> Result<Self, TransportError> {
        let svc = LoopServices::open(opts, "fuzzloop-plant")?;
        let names = &svc.names;
        // The descriptor publisher first: a second plant on the loop is refused here.
        let descriptor_pub = publisher(&svc.descriptor, names.descriptor(), "plant")?;
        let hello_sub = subscriber(&svc.hello, names.hello())?;
        let telemetry_svc =
            pubsub::<Telemetry>(&svc.node, names.telemetry(), &services::TELEMETRY)?;
        let telemetry_pub = publisher(&telemetry_svc, names.telemetry(), "plant")?;
        let command_sub = subscriber(&svc.command, names.command())?;
        let output_notifier = notifier(&svc.output_event, names.plant_output_event())?;
        let command_listener = if opts.listen {
            Some(listener(&svc.command_event, names.command_event())?)
        } else {
            None
        };
        // The controller publishes the commands: whether it is dead is asked on `command`.
        let monitor =
            PeerMonitor::spawn::<Command>(opts, names.command(), services::COMMAND, "plant")?;
        Ok(Iceoryx2Plant {
            monitor,
            output_slot: None,
            descriptor_pub,
            hello_sub,
            output_pub: None,
            command_sub,
            telemetry_pub,
            output_notifier,
            command_listener,
            _telemetry_svc: telemetry_svc,
            svc,
        })
    }

    /// The service names of this loop.
    pub fn names(&self) -> &ServiceNames {
        &self.svc.names
    }
}

impl PlantTransport for Iceoryx2Plant {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn publish_descriptor(&mut self, d: &PlantDescriptor) -> Result<(), TransportError> {
        send(&self.descriptor_pub, *d, "PlantDescriptor")
    }

    fn refresh(&mut self) -> Result<(), TransportError> {
        self.descriptor_pub
            .update_connections()
            .map_err(|e| TransportError::Send {
                what: "PlantDescriptor",
                reason: format!("update_connections: {e:?}"),
            })
    }

    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError> {
        take(&self.hello_sub, "ControllerHello")
    }

    fn open_data(&mut self) -> Result<(), TransportError> {
        if self.output_pub.is_none() {
            let name = *self.svc.names.plant_output();
            let svc = self.svc.open_output()?;
            self.output_pub = Some(publisher(svc, &name, "plant")?);
        }
        Ok(())
    }

    fn controller_connected(&mut self) -> Result<bool, TransportError> {
        Ok(self
            .svc
            .output
            .as_ref()
            .is_some_and(|o| o.dynamic_config().number_of_subscribers() > 0))
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(self.svc.command.dynamic_config().number_of_publishers() > 0)
    }

    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        self.monitor.ask();
        Ok(())
    }

    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(self.monitor.poll())
    }

    #[inline]
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        let Some(p) = &self.output_pub else {
            return Err(not_open("PlantOutput"));
        };
        send_preloaned(p, &mut self.output_slot, *y, "PlantOutput")?;
        notify(&self.output_notifier, "PlantOutput")
    }

    #[inline]
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        take(&self.command_sub, "Command")
    }

    fn block_for_command(&mut self, timeout: Duration) -> Result<(), TransportError> {
        block(self.command_listener.as_ref(), timeout, "Command")
    }

    #[inline]
    fn publish_telemetry(&mut self, t: &Telemetry) -> Result<(), TransportError> {
        send(&self.telemetry_pub, *t, "Telemetry")
    }

    fn idle(&mut self) -> Result<(), TransportError> {
        if let Some(p) = &self.output_pub {
            preload(p, &mut self.output_slot);
        }
        Ok(())
    }
}

/// The controller's end of a loop over iceoryx2. It never opens the telemetry service.
///
/// Field order is drop order: ports, then services, then the node.
pub struct Iceoryx2Controller {
    monitor: Option<PeerMonitor>,
    command_slot: Option<Slot<Command>>,
    hello_pub: Publisher<Svc, ControllerHello, ()>,
    descriptor_sub: Subscriber<Svc, PlantDescriptor, ()>,
    command_pub: Publisher<Svc, Command, ()>,
    output_sub: Option<Subscriber<Svc, PlantOutput, ()>>,
    command_notifier: Notifier<Svc>,
    output_listener: Option<Listener<Svc>>,
    /// For the peer monitor, spawned by `open_data`.
    opts: Iceoryx2Options,
    svc: LoopServices,
}

impl Debug for Iceoryx2Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Iceoryx2Controller")
            .field("loop", &self.svc.names.loop_name())
            .field("listening", &self.output_listener.is_some())
            .finish()
    }
}

impl Iceoryx2Controller {
    /// Creates the controller's node and all its services and ports, the `plant-output`
    /// subscriber too (for tests and tools that do the handshake by hand; see
    /// [`open_handshake`](Self::open_handshake)). Fails with [`TransportError::Busy`] when
    /// another controller runs on this loop.
    pub fn open(opts: &Iceoryx2Options) -> Result<Self, TransportError> {
        let mut c = Self::open_handshake(opts)?;
        c.open_data()?;
        Ok(c)
    }

    /// Creates the controller's node, its handshake ports first, and every other port but the
    /// `plant-output` subscriber, which [`open_data`](ControllerTransport::open_data) creates
    /// once a descriptor was accepted and before the hello answers it, so that the plant's
    /// first sample finds the subscriber (PROTOCOL.md §3). Fails with [`TransportError::Busy`]
    /// when another controller runs on this loop.
    pub fn open_handshake(opts: &Iceoryx2Options) -> Result<Self, TransportError> {
        let svc = LoopServices::open(opts, "fuzzloop-controller")?;
        let names = &svc.names;
        // Publishers first: a second controller on the loop is refused here.
        let hello_pub = publisher(&svc.hello, names.hello(), "controller")?;
        let descriptor_sub = subscriber(&svc.descriptor, names.descriptor())?;
        let command_pub = publisher(&svc.command, names.command(), "controller")?;
        let command_notifier = notifier(&svc.command_event, names.command_event())?;
        let output_listener = if opts.listen {
            Some(listener(&svc.output_event, names.plant_output_event())?)
        } else {
            None
        };
        Ok(Iceoryx2Controller {
            monitor: None,
            command_slot: None,
            hello_pub,
            descriptor_sub,
            command_pub,
            output_sub: None,
            command_notifier,
            output_listener,
            opts: opts.clone(),
            svc,
        })
    }

    /// The service names of this loop.
    pub fn names(&self) -> &ServiceNames {
        &self.svc.names
    }
}

impl ControllerTransport for Iceoryx2Controller {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError> {
        take_newest(&self.descriptor_sub, "PlantDescriptor")
    }

    fn publish_hello(&mut self, h: &ControllerHello) -> Result<(), TransportError> {
        send(&self.hello_pub, *h, "ControllerHello")
    }

    fn open_data(&mut self) -> Result<(), TransportError> {
        if self.output_sub.is_none() {
            let name = *self.svc.names.plant_output();
            let svc = self.svc.open_output()?;
            self.output_sub = Some(subscriber(svc, &name)?);
        }
        if self.monitor.is_none() {
            // The plant publishes the outputs: whether it is dead is asked on `plant-output`.
            self.monitor = Some(PeerMonitor::spawn::<PlantOutput>(
                &self.opts,
                self.svc.names.plant_output(),
                services::PLANT_OUTPUT,
                "controller",
            )?);
        }
        Ok(())
    }

    fn peer_present(&mut self) -> Result<bool, TransportError> {
        // Before the handshake accepted (a refusal's wait for the plant to leave): whether a
        // plant still holds the descriptor.
        Ok(match &self.svc.output {
            Some(o) if self.output_sub.is_some() => o.dynamic_config().number_of_publishers() > 0,
            _ => self.svc.descriptor.dynamic_config().number_of_publishers() > 0,
        })
    }

    fn ask_peer_state(&mut self) -> Result<(), TransportError> {
        if let Some(m) = &mut self.monitor {
            m.ask();
        }
        Ok(())
    }

    fn poll_peer_state(&mut self) -> Result<Option<PeerState>, TransportError> {
        Ok(self.monitor.as_mut().and_then(PeerMonitor::poll))
    }

    fn describe_absent_plant(&mut self) -> Option<String> {
        let names = &self.svc.names;
        let holder = |state: Result<PeerState, TransportError>| match state {
            Ok(PeerState::Alive { pid }) => Some(format!("alive{}", pid_text(pid))),
            Ok(PeerState::Dead { pid, .. }) => Some(format!("dead{}", pid_text(pid))),
            Ok(PeerState::Unknown) => Some("of another user, or unknown".into()),
            Ok(PeerState::Gone) | Err(_) => None,
        };
        let output = self
            .svc
            .output
            .as_ref()
            .and_then(|o| holder(publisher_state(o)));
        let descriptor = holder(publisher_state(&self.svc.descriptor));
        Some(match (output, descriptor) {
            (None, None) => format!(
                "no process holds a publisher of `{}` or `{}`: no plant opened this loop's \
                 services (iceoryx2 refuses a plant whose payload types or service settings \
                 differ when it opens them; that plant says what differs on its own stderr)",
                names.plant_output().as_str(),
                names.descriptor().as_str()
            ),
            (Some(o), None) => format!(
                "a plant holds `{}` (its node is {o}) but no publisher of `{}`: it stopped \
                 before announcing itself",
                names.plant_output().as_str(),
                names.descriptor().as_str()
            ),
            (o, Some(d)) => format!(
                "a plant holds `{}` (its node is {d}){} but its descriptor never came or was not \
                 readable",
                names.descriptor().as_str(),
                if o.is_some() {
                    " and `plant-output`"
                } else {
                    ""
                }
            ),
        })
    }

    #[inline]
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError> {
        match &self.output_sub {
            Some(s) => take(s, "PlantOutput"),
            None => Ok(None),
        }
    }

    fn block_for_output(&mut self, timeout: Duration) -> Result<(), TransportError> {
        block(self.output_listener.as_ref(), timeout, "PlantOutput")
    }

    #[inline]
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError> {
        send_preloaned(&self.command_pub, &mut self.command_slot, *c, "Command")?;
        notify(&self.command_notifier, "Command")
    }

    fn idle(&mut self) -> Result<(), TransportError> {
        preload(&self.command_pub, &mut self.command_slot);
        Ok(())
    }
}
