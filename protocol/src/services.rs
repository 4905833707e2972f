//! Service names derived from a loop name, and the service settings both sides must use.
//!
//! Every service of loop `<loop>` is named `fuzzloop/<loop>/<what>`, so two loops with different
//! names run side by side without crosstalk. The settings are fixed by the protocol: whichever
//! side creates a service creates it with these values, and whichever side opens it asks for
//! them, so that a second plant or controller on the same loop is refused by iceoryx2
//! (`max_publishers = 1`).
//!
//! iceoryx2 checks an opener's *explicitly requested* settings only as lower bounds against the
//! creator's (`existing >= requested`), so a foreign creator with larger limits is accepted. The
//! single-publisher rule holds only when the creator used these values: every fuzzloop
//! participant, in any language, must create and open with them.

use core::fmt::Debug;

use iceoryx2::prelude::{IceoryxSend, ServiceName, ZeroCopySend};
use iceoryx2::service::Service;
use iceoryx2::service::builder::{event, publish_subscribe};

/// The first component of every fuzzloop service name.
pub const SERVICE_PREFIX: &str = "fuzzloop";
/// The longest loop name accepted, in bytes.
pub const MAX_LOOP_NAME_LEN: usize = 64;
/// While it waits for an accepted [`ControllerHello`](crate::ControllerHello), the plant
/// re-publishes its descriptor at this period (ms).
pub const DESCRIPTOR_RESEND_PERIOD_MS: u64 = 100;
/// The event id a notifier sends on the `*-event` services after each sample it publishes.
pub const EVENT_SAMPLE_PUBLISHED: usize = 1;

/// The default iceoryx2 `global.prefix` of OS user `uid` starts with this, then the uid, then
/// [`IOX_PREFIX_TAIL`]: `fuzzloop_u<uid>_` ([`default_iox_prefix`]). Each user has a domain of
/// their own by default, so another user's processes never meet, nor can stop, theirs.
pub const IOX_PREFIX_HEAD: &str = "fuzzloop_u";
/// The end of the default prefix.
pub const IOX_PREFIX_TAIL: &str = "_";
/// The default iceoryx2 `global.root-path` of OS user `uid` starts with this, then the uid, then
/// [`IOX_ROOT_TAIL`]: `/tmp/fuzzloop-<uid>/` ([`default_iox_root`]).
pub const IOX_ROOT_HEAD: &str = "/tmp/fuzzloop-";
/// The end of the default root path.
pub const IOX_ROOT_TAIL: &str = "/";

/// The default iceoryx2 prefix of OS user `uid` (the effective uid): `fuzzloop_u<uid>_`.
pub fn default_iox_prefix(uid: u32) -> String {
    format!("{IOX_PREFIX_HEAD}{uid}{IOX_PREFIX_TAIL}")
}

/// The default iceoryx2 root path of OS user `uid` (the effective uid): `/tmp/fuzzloop-<uid>/`.
pub fn default_iox_root(uid: u32) -> String {
    format!("{IOX_ROOT_HEAD}{uid}{IOX_ROOT_TAIL}")
}

/// Why a loop name cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LoopNameError {
    /// The name is empty.
    #[error("loop name is empty")]
    Empty,
    /// The name is longer than [`MAX_LOOP_NAME_LEN`].
    #[error("loop name is {0} bytes long, at most {MAX_LOOP_NAME_LEN} are allowed")]
    TooLong(usize),
    /// The name has a character outside `A-Z a-z 0-9 _ -`.
    #[error("loop name {0:?} may contain only A-Z, a-z, 0-9, '_' and '-'")]
    BadCharacter(String),
    /// iceoryx2 refused the resulting service name (should not happen for a valid loop name).
    #[error("iceoryx2 refused service name {0:?}")]
    Refused(String),
}

/// Checks a loop name: 1..=[`MAX_LOOP_NAME_LEN`] bytes of `A-Z a-z 0-9 _ -`.
pub fn check_loop_name(name: &str) -> Result<(), LoopNameError> {
    if name.is_empty() {
        return Err(LoopNameError::Empty);
    }
    if name.len() > MAX_LOOP_NAME_LEN {
        return Err(LoopNameError::TooLong(name.len()));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(LoopNameError::BadCharacter(name.to_owned()));
    }
    Ok(())
}

/// `fuzzloop/<loop>/<what>`, unchecked.
pub fn service_name_string(loop_name: &str, what: &str) -> String {
    format!("{SERVICE_PREFIX}/{loop_name}/{what}")
}

/// All service names of one loop.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    loop_name: String,
    plant_output: ServiceName,
    command: ServiceName,
    telemetry: ServiceName,
    descriptor: ServiceName,
    hello: ServiceName,
    plant_output_event: ServiceName,
    command_event: ServiceName,
}

impl ServiceNames {
    /// The names of loop `loop_name`, which must pass [`check_loop_name`].
    pub fn new(loop_name: &str) -> Result<Self, LoopNameError> {
        check_loop_name(loop_name)?;
        let name = |what: &str| {
            let s = service_name_string(loop_name, what);
            ServiceName::new(&s).map_err(|_| LoopNameError::Refused(s))
        };
        Ok(Self {
            loop_name: loop_name.to_owned(),
            plant_output: name("plant-output")?,
            command: name("command")?,
            telemetry: name("telemetry")?,
            descriptor: name("descriptor")?,
            hello: name("hello")?,
            plant_output_event: name("plant-output-event")?,
            command_event: name("command-event")?,
        })
    }

    /// The loop name these names derive from.
    pub fn loop_name(&self) -> &str {
        &self.loop_name
    }

    /// `fuzzloop/<loop>/plant-output`: publish-subscribe, [`PlantOutput`](crate::PlantOutput),
    /// plant → controller, settings [`PLANT_OUTPUT`].
    pub fn plant_output(&self) -> &ServiceName {
        &self.plant_output
    }

    /// `fuzzloop/<loop>/command`: publish-subscribe, [`Command`](crate::Command),
    /// controller → plant, settings [`COMMAND`].
    pub fn command(&self) -> &ServiceName {
        &self.command
    }

    /// `fuzzloop/<loop>/telemetry`: publish-subscribe, [`Telemetry`](crate::Telemetry),
    /// plant → recorder, settings [`TELEMETRY`]. The controller never opens it.
    pub fn telemetry(&self) -> &ServiceName {
        &self.telemetry
    }

    /// `fuzzloop/<loop>/descriptor`: publish-subscribe,
    /// [`PlantDescriptor`](crate::PlantDescriptor), plant → controller, settings [`DESCRIPTOR`].
    pub fn descriptor(&self) -> &ServiceName {
        &self.descriptor
    }

    /// `fuzzloop/<loop>/hello`: publish-subscribe, [`ControllerHello`](crate::ControllerHello),
    /// controller → plant, settings [`HELLO`].
    pub fn hello(&self) -> &ServiceName {
        &self.hello
    }

    /// `fuzzloop/<loop>/plant-output-event`: event; the plant notifies
    /// [`EVENT_SAMPLE_PUBLISHED`] after each [`PlantOutput`](crate::PlantOutput), for a controller
    /// with the `blocking` wait. Settings [`PLANT_OUTPUT_EVENT`].
    pub fn plant_output_event(&self) -> &ServiceName {
        &self.plant_output_event
    }

    /// `fuzzloop/<loop>/command-event`: event; the controller notifies
    /// [`EVENT_SAMPLE_PUBLISHED`] after each [`Command`](crate::Command), for a plant that waits
    /// for its command with a blocking wait. Settings [`COMMAND_EVENT`].
    pub fn command_event(&self) -> &ServiceName {
        &self.command_event
    }
}

/// The settings of a publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubSettings {
    /// `history_size`: samples a late subscriber receives on connecting.
    pub history_size: usize,
    /// `subscriber_max_buffer_size`: samples a subscriber's queue holds.
    pub subscriber_max_buffer_size: usize,
    /// `max_publishers`.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
    /// `max_nodes`: nodes that may open the service at once.
    pub max_nodes: usize,
    /// `enable_safe_overflow`: a full queue drops its oldest sample (the publisher never blocks).
    pub enable_safe_overflow: bool,
}

impl PubSubSettings {
    /// Applies every setting to an iceoryx2 publish-subscribe builder (before `open_or_create`).
    pub fn apply<P, H, S>(
        &self,
        builder: publish_subscribe::Builder<P, H, S>,
    ) -> publish_subscribe::Builder<P, H, S>
    where
        P: Debug + IceoryxSend + ?Sized,
        H: Debug + ZeroCopySend,
        S: Service,
    {
        builder
            .history_size(self.history_size)
            .subscriber_max_buffer_size(self.subscriber_max_buffer_size)
            .max_publishers(self.max_publishers)
            .max_subscribers(self.max_subscribers)
            .max_nodes(self.max_nodes)
            .enable_safe_overflow(self.enable_safe_overflow)
    }
}

/// The settings of an event service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventSettings {
    /// `max_notifiers`.
    pub max_notifiers: usize,
    /// `max_listeners`.
    pub max_listeners: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
    /// `event_id_max_value`.
    pub event_id_max_value: usize,
}

impl EventSettings {
    /// Applies every setting to an iceoryx2 event builder (before `open_or_create`).
    pub fn apply<S: Service>(&self, builder: event::Builder<S>) -> event::Builder<S> {
        builder
            .max_notifiers(self.max_notifiers)
            .max_listeners(self.max_listeners)
            .max_nodes(self.max_nodes)
            .event_id_max_value(self.event_id_max_value)
    }
}

/// `plant-output`: no history (an old y is useless), a short queue the controller drains to the
/// newest sample, one publisher (the plant).
pub const PLANT_OUTPUT: PubSubSettings = PubSubSettings {
    history_size: 0,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    enable_safe_overflow: true,
};

/// `command`: no history, a short queue the plant drains, one publisher (the controller).
pub const COMMAND: PubSubSettings = PubSubSettings {
    history_size: 0,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    enable_safe_overflow: true,
};

/// `telemetry`: no history, a deep queue so that a recorder may lag behind, one publisher.
pub const TELEMETRY: PubSubSettings = PubSubSettings {
    history_size: 0,
    subscriber_max_buffer_size: 1024,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    enable_safe_overflow: true,
};

/// `descriptor`: history 1, so that a controller that starts after the plant still receives the
/// latest descriptor; one publisher (the plant).
pub const DESCRIPTOR: PubSubSettings = PubSubSettings {
    history_size: 1,
    subscriber_max_buffer_size: 2,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    enable_safe_overflow: true,
};

/// `hello`: history 1, so that a plant that (re)opens the service still receives the latest
/// hello; one publisher (the controller).
pub const HELLO: PubSubSettings = PubSubSettings {
    history_size: 1,
    subscriber_max_buffer_size: 2,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    enable_safe_overflow: true,
};

/// `plant-output-event`: one notifier (the plant).
pub const PLANT_OUTPUT_EVENT: EventSettings = EventSettings {
    max_notifiers: 1,
    max_listeners: 4,
    max_nodes: 8,
    event_id_max_value: 255,
};

/// `command-event`: one notifier (the controller).
pub const COMMAND_EVENT: EventSettings = EventSettings {
    max_notifiers: 1,
    max_listeners: 4,
    max_nodes: 8,
    event_id_max_value: 255,
};

// The sample event id must be one the event services accept.
const _: () = assert!(
    EVENT_SAMPLE_PUBLISHED <= PLANT_OUTPUT_EVENT.event_id_max_value
        && EVENT_SAMPLE_PUBLISHED <= COMMAND_EVENT.event_id_max_value
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_derive_from_the_loop_name() {
        let n = ServiceNames::new("bench-1").unwrap();
        assert_eq!(n.loop_name(), "bench-1");
        assert_eq!(n.plant_output().as_str(), "fuzzloop/bench-1/plant-output");
        assert_eq!(n.command().as_str(), "fuzzloop/bench-1/command");
        assert_eq!(n.telemetry().as_str(), "fuzzloop/bench-1/telemetry");
        assert_eq!(n.descriptor().as_str(), "fuzzloop/bench-1/descriptor");
        assert_eq!(n.hello().as_str(), "fuzzloop/bench-1/hello");
        assert_eq!(
            n.plant_output_event().as_str(),
            "fuzzloop/bench-1/plant-output-event"
        );
        assert_eq!(n.command_event().as_str(), "fuzzloop/bench-1/command-event");
        assert_ne!(ServiceNames::new("other").unwrap().command(), n.command());
    }

    #[test]
    fn bad_loop_names_are_refused() {
        assert_eq!(ServiceNames::new(""), Err(LoopNameError::Empty));
        assert_eq!(
            ServiceNames::new(&"a".repeat(65)),
            Err(LoopNameError::TooLong(65))
        );
        assert!(ServiceNames::new(&"a".repeat(64)).is_ok());
        for bad in ["a/b", "a b", "ä", "a.b", "../x"] {
            assert!(
                matches!(ServiceNames::new(bad), Err(LoopNameError::BadCharacter(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn settings_are_consistent() {
        for s in [PLANT_OUTPUT, COMMAND, TELEMETRY, DESCRIPTOR, HELLO] {
            // iceoryx2 requires buffer >= history without safe overflow; we keep it always.
            assert!(s.subscriber_max_buffer_size >= s.history_size);
            assert_eq!(s.max_publishers, 1);
            assert!(s.enable_safe_overflow);
        }
    }
}
