//! The stack's iceoryx2 services in one registry: each service's name, its payload type and the
//! one helper that opens it, so that every process (rt-loop, inference, the camera, the
//! trainer, the demo) opens the same service the same way. Feature `bus`.
//!
//! | service | payload | publisher → subscriber | wake-up event |
//! |---|---|---|---|
//! | [`ROBOT_STATE`] | [`RobotState`] | rt-loop → inference, scene | — |
//! | [`POINT_CLOUD`] | [`PointCloud`] | camera → inference | — |
//! | [`CHUNK_REQUEST`] | [`ChunkRequest`] | rt-loop → inference | [`CHUNK_REQUEST_WAKE`] |
//! | [`ACTION_CHUNK`] | [`ActionChunk`] | inference → rt-loop | [`ACTION_CHUNK_WAKE`] |
//! | [`ADAPTER`] | [`AdapterCommand`] | trainer, demo → inference | [`ADAPTER_WAKE`] |
//! | [`TELEMETRY`] | [`Telemetry`] | rt-loop → tools | — |
//! | [`INFERENCE_STATUS`] | [`InferenceStatus`] | inference → tools | — |
//!
//! Every service is opened with `open_or_create` and iceoryx2's default settings, under an
//! optional name prefix ([`crate::services::scoped`]) so that several stacks share a machine.

use crate::camera_to_inference::PointCloud;
use crate::inference_to_rt::ActionChunk;
use crate::inference_to_tools::InferenceStatus;
use crate::rt_to_inference::{ChunkRequest, RobotState};
use crate::rt_to_tools::Telemetry;
use crate::services::{self, scoped};
use crate::trainer_to_inference::{AdapterAction, AdapterCommand};
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::marker::PhantomData;

/// A publish-subscribe service of the registry: its name and its payload type.
pub struct Topic<T> {
    name: &'static str,
    _payload: PhantomData<fn() -> T>,
}

/// An event service of the registry (a wake-up that goes with a topic of the same name).
pub struct Wake {
    name: &'static str,
}

/// Robot state, every control cycle.
pub const ROBOT_STATE: Topic<RobotState> = Topic::new(services::ROBOT_STATE);
/// Point clouds from the camera (or the scene simulator).
pub const POINT_CLOUD: Topic<PointCloud> = Topic::new(services::POINT_CLOUD);
/// Requests for the next action chunk.
pub const CHUNK_REQUEST: Topic<ChunkRequest> = Topic::new(services::CHUNK_REQUEST);
/// Wakes inference when a chunk request was published.
pub const CHUNK_REQUEST_WAKE: Wake = Wake::new(services::CHUNK_REQUEST);
/// Action chunks.
pub const ACTION_CHUNK: Topic<ActionChunk> = Topic::new(services::ACTION_CHUNK);
/// Wakes rt-loop's side when a chunk was published.
pub const ACTION_CHUNK_WAKE: Wake = Wake::new(services::ACTION_CHUNK);
/// Adapter announcements (load, roll back, unload).
pub const ADAPTER: Topic<AdapterCommand> = Topic::new(services::ADAPTER);
/// Wakes inference when an adapter command was published.
pub const ADAPTER_WAKE: Wake = Wake::new(services::ADAPTER);
/// rt-loop's cycle statistics and correction activity.
pub const TELEMETRY: Topic<Telemetry> = Topic::new(services::TELEMETRY);
/// Inference's readiness and serving statistics.
pub const INFERENCE_STATUS: Topic<InferenceStatus> = Topic::new(services::INFERENCE_STATUS);

/// The iceoryx2 node type of every process.
pub type BusNode = Node<ipc::Service>;
/// A publish-subscribe service, opened.
pub type TopicPorts<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// An event service, opened.
pub type WakePorts = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
/// A publisher of a topic's payload.
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
/// A subscriber to a topic's payload.
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>;
/// The sending side of a wake-up.
pub type Notifier = iceoryx2::port::notifier::Notifier<ipc::Service>;
/// The waiting side of a wake-up.
pub type Listener = iceoryx2::port::listener::Listener<ipc::Service>;

/// Everything that can fail while opening the bus. Each variant names the service (with its
/// prefix) and keeps iceoryx2's own reason.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The prefix made a name iceoryx2 does not accept (too long, bad characters).
    #[error("{service:?} is not a valid iceoryx2 service name: {reason}")]
    Name {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The process's iceoryx2 node could not be created.
    #[error("iceoryx2 node: {reason}")]
    Node {
        /// iceoryx2's reason.
        reason: String,
    },
    /// The service could not be opened or created (e.g. another payload type under its name).
    #[error("service {service}: {reason}")]
    Service {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("{port} of {service}: {reason}")]
    Port {
        /// The full service name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A sample could not be sent or its wake-up not be notified.
    #[error("{service}: sending: {reason}")]
    Send {
        /// The full service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// An announcement that cannot be made (path too long or not UTF-8, a bad hash).
    #[error("adapter announcement: {0}")]
    Announcement(String),
}

fn reason(e: impl Debug) -> String {
    format!("{e:?}")
}

fn service_name(full: &str) -> Result<ServiceName, BusError> {
    full.try_into().map_err(|e| BusError::Name {
        service: full.to_owned(),
        reason: reason(e),
    })
}

/// How the node treats SIGINT / SIGTERM.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signals {
    /// iceoryx2 handles termination requests (a process whose loop polls them).
    Handled,
    /// The process handles its own signals (it has a ctrlc handler, or is a library user).
    Ignored,
}

/// The process's iceoryx2 node.
pub fn node(signals: Signals) -> Result<BusNode, BusError> {
    let mode = match signals {
        Signals::Handled => SignalHandlingMode::HandleTerminationRequests,
        Signals::Ignored => SignalHandlingMode::Disabled,
    };
    NodeBuilder::new()
        .signal_handling_mode(mode)
        .create::<ipc::Service>()
        .map_err(|e| BusError::Node { reason: reason(e) })
}

impl<T> Topic<T> {
    /// A topic named `name`. The stack's services are the constants above; another name is
    /// for benchmarks and tests that need a service of their own.
    pub const fn new(name: &'static str) -> Self {
        Self {
            name,
            _payload: PhantomData,
        }
    }

    /// The service's name without a prefix (`flowcorrect/<name>`).
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The full service name under `prefix`.
    pub fn full_name(&self, prefix: &str) -> String {
        scoped(prefix, self.name)
    }
}

impl<T: Debug + ZeroCopySend + 'static> Topic<T> {
    /// Opens (or creates) the service under `prefix`.
    pub fn open(&self, node: &BusNode, prefix: &str) -> Result<TopicPorts<T>, BusError> {
        let full = self.full_name(prefix);
        node.service_builder(&service_name(&full)?)
            .publish_subscribe::<T>()
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: full,
                reason: reason(e),
            })
    }

    /// A publisher on the service under `prefix`.
    pub fn publisher(&self, node: &BusNode, prefix: &str) -> Result<Publisher<T>, BusError> {
        self.open(node, prefix)?
            .publisher_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: self.full_name(prefix),
                port: "publisher",
                reason: reason(e),
            })
    }

    /// A subscriber to the service under `prefix`.
    pub fn subscriber(&self, node: &BusNode, prefix: &str) -> Result<Subscriber<T>, BusError> {
        self.open(node, prefix)?
            .subscriber_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: self.full_name(prefix),
                port: "subscriber",
                reason: reason(e),
            })
    }
}

impl Wake {
    const fn new(name: &'static str) -> Self {
        Self { name }
    }

    /// The full service name under `prefix`.
    pub fn full_name(&self, prefix: &str) -> String {
        scoped(prefix, self.name)
    }

    /// Opens (or creates) the event service under `prefix`.
    pub fn open(&self, node: &BusNode, prefix: &str) -> Result<WakePorts, BusError> {
        let full = self.full_name(prefix);
        node.service_builder(&service_name(&full)?)
            .event()
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: full,
                reason: reason(e),
            })
    }

    /// The notifying side under `prefix`.
    pub fn notifier(&self, node: &BusNode, prefix: &str) -> Result<Notifier, BusError> {
        self.open(node, prefix)?
            .notifier_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: self.full_name(prefix),
                port: "notifier",
                reason: reason(e),
            })
    }

    /// The waiting side under `prefix`.
    pub fn listener(&self, node: &BusNode, prefix: &str) -> Result<Listener, BusError> {
        self.open(node, prefix)?
            .listener_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: self.full_name(prefix),
                port: "listener",
                reason: reason(e),
            })
    }
}

/// The sending side of [`ADAPTER`]: what a trainer (or a supervisor holding the trainer's
/// package) uses to tell inference to load, roll back or unload an adapter. A command's sample
/// lives in this publisher's shared memory, so the announcer must outlive the subscriber's
/// receive: keep it open (a supervisor opens it once, before the robot runs) or linger after
/// the last send (`trainer announce`).
pub struct AdapterAnnouncer {
    _node: BusNode,
    publisher: Publisher<AdapterCommand>,
    notifier: Notifier,
    full: String,
}

impl AdapterAnnouncer {
    /// Opens [`ADAPTER`] and [`ADAPTER_WAKE`] under `prefix`.
    pub fn open(prefix: &str) -> Result<Self, BusError> {
        let node = node(Signals::Ignored)?;
        let publisher = ADAPTER.publisher(&node, prefix)?;
        let notifier = ADAPTER_WAKE.notifier(&node, prefix)?;
        Ok(Self {
            _node: node,
            publisher,
            notifier,
            full: ADAPTER.full_name(prefix),
        })
    }

    /// The full service name.
    pub fn service(&self) -> &str {
        &self.full
    }

    /// Asks inference to load the package at `path` (absolute: inference may run elsewhere),
    /// `sha256_hex` being the hash of its `adapter.toml`; how many subscribers it reached.
    pub fn load(
        &self,
        path: &std::path::Path,
        version: u32,
        sha256_hex: &str,
    ) -> Result<usize, BusError> {
        let path_str = path.to_str().ok_or_else(|| {
            BusError::Announcement(format!("{}: adapter path is not UTF-8", path.display()))
        })?;
        let sha = decode_sha256(sha256_hex).ok_or_else(|| {
            BusError::Announcement(format!(
                "{sha256_hex:?} is not a sha256 (64 hexadecimal digits)"
            ))
        })?;
        let mut cmd = AdapterCommand::load(path_str, version, sha).ok_or_else(|| {
            BusError::Announcement(format!(
                "{path_str}: path longer than the {} bytes an announcement carries",
                crate::dims::PATH_CAPACITY
            ))
        })?;
        cmd.header =
            crate::header::Header::new(u64::from(version), crate::clock::monotonic_now_ns());
        self.send(cmd)
    }

    /// Asks inference to drop its adapter and serve the base policy.
    pub fn unload(&self) -> Result<usize, BusError> {
        let mut cmd = AdapterCommand::simple(AdapterAction::Unload);
        cmd.header = crate::header::Header::new(0, crate::clock::monotonic_now_ns());
        self.send(cmd)
    }

    /// Sends `cmd` and wakes the subscriber; how many subscribers it reached.
    pub fn send(&self, cmd: AdapterCommand) -> Result<usize, BusError> {
        let send_error = |e| BusError::Send {
            service: self.full.clone(),
            reason: reason(e),
        };
        let delivered = self.publisher.send_copy(cmd).map_err(send_error)?;
        self.notifier.notify().map_err(|e| BusError::Send {
            service: self.full.clone(),
            reason: reason(e),
        })?;
        Ok(delivered)
    }
}

/// 64 hexadecimal digits as 32 bytes.
fn decode_sha256(digits: &str) -> Option<[u8; 32]> {
    let mut out = [0u8; 32];
    hex::decode_to_slice(digits, &mut out).ok().map(|()| out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_digits_decode_and_bad_ones_are_refused() {
        let hex = "00ff10".to_owned() + &"a".repeat(58);
        let sha = decode_sha256(&hex).unwrap();
        assert_eq!(&sha[..3], &[0x00, 0xff, 0x10]);
        assert_eq!(sha[3], 0xaa);
        assert!(decode_sha256("00").is_none());
        assert!(decode_sha256(&"g".repeat(64)).is_none());
    }

    #[test]
    fn names_carry_the_prefix() {
        assert_eq!(ROBOT_STATE.full_name(""), "flowcorrect/robot_state");
        assert_eq!(
            INFERENCE_STATUS.full_name("run-1"),
            "run-1/flowcorrect/inference_status"
        );
        assert_eq!(
            ADAPTER_WAKE.full_name("p"),
            ADAPTER.full_name("p"),
            "a wake-up shares its topic's name"
        );
    }
}
