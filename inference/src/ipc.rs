//! The iceoryx2 edge of the inference process: subscribers for `robot_state`, `point_cloud`,
//! `chunk_request` and `adapter`, the `action_chunk` publisher, and the events that wake each
//! side (an event service of the same name as the `chunk_request`, `adapter` and
//! `action_chunk` publish-subscribe services; notifying it is optional, a poll every
//! [`POLL`] covers a peer that does not).

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::camera_to_inference::PointCloud;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::services::{self, scoped};
use shm_types::trainer_to_inference::AdapterCommand;
use std::fmt::Debug;
use std::time::Duration;

/// Longest wait for a wake-up before the inputs are polled anyway.
pub const POLL: Duration = Duration::from_millis(1);

/// Opens (or creates) the publish-subscribe service `name` under `prefix`.
pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    name: &str,
) -> anyhow::Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
> {
    let full = scoped(prefix, name);
    let sn: ServiceName = full
        .as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("service name {full:?}: {e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("service {full}: {e:?}"))
}

/// Opens (or creates) the event service `name` under `prefix`.
pub fn event(
    node: &Node<ipc::Service>,
    prefix: &str,
    name: &str,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    let full = scoped(prefix, name);
    let sn: ServiceName = full
        .as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("service name {full:?}: {e:?}"))?;
    node.service_builder(&sn)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("event service {full}: {e:?}"))
}

/// The ports of the inference process.
pub struct Ports {
    /// The node.
    pub node: Node<ipc::Service>,
    /// Robot states from rt-loop.
    pub robot_state: Subscriber<ipc::Service, RobotState, ()>,
    /// Point clouds from the camera or scene simulator.
    pub point_cloud: Subscriber<ipc::Service, PointCloud, ()>,
    /// Chunk requests from rt-loop.
    pub chunk_request: Subscriber<ipc::Service, ChunkRequest, ()>,
    /// Adapter commands.
    pub adapter: Subscriber<ipc::Service, AdapterCommand, ()>,
    /// Action chunks to rt-loop.
    pub action_chunk: Publisher<ipc::Service, ActionChunk, ()>,
    /// Wake-ups for chunk requests.
    pub request_wake: Listener<ipc::Service>,
    /// Wake-ups for adapter commands.
    pub adapter_wake: Listener<ipc::Service>,
    /// Tells rt-loop a chunk was published.
    pub chunk_notify: Notifier<ipc::Service>,
}

fn port<T, E: Debug>(what: &str, r: Result<T, E>) -> anyhow::Result<T> {
    r.map_err(|e| anyhow::anyhow!("{what}: {e:?}"))
}

impl Ports {
    /// Opens every port under the service-name `prefix`.
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let node = port("iceoryx2 node", NodeBuilder::new().create::<ipc::Service>())?;
        let robot_state = port(
            "robot_state subscriber",
            pubsub::<RobotState>(&node, prefix, services::ROBOT_STATE)?
                .subscriber_builder()
                .create(),
        )?;
        let point_cloud = port(
            "point_cloud subscriber",
            pubsub::<PointCloud>(&node, prefix, services::POINT_CLOUD)?
                .subscriber_builder()
                .create(),
        )?;
        let chunk_request = port(
            "chunk_request subscriber",
            pubsub::<ChunkRequest>(&node, prefix, services::CHUNK_REQUEST)?
                .subscriber_builder()
                .create(),
        )?;
        let adapter = port(
            "adapter subscriber",
            pubsub::<AdapterCommand>(&node, prefix, services::ADAPTER)?
                .subscriber_builder()
                .create(),
        )?;
        let action_chunk = port(
            "action_chunk publisher",
            pubsub::<ActionChunk>(&node, prefix, services::ACTION_CHUNK)?
                .publisher_builder()
                .create(),
        )?;
        let request_wake = port(
            "chunk_request listener",
            event(&node, prefix, services::CHUNK_REQUEST)?
                .listener_builder()
                .create(),
        )?;
        let adapter_wake = port(
            "adapter listener",
            event(&node, prefix, services::ADAPTER)?
                .listener_builder()
                .create(),
        )?;
        let chunk_notify = port(
            "action_chunk notifier",
            event(&node, prefix, services::ACTION_CHUNK)?
                .notifier_builder()
                .create(),
        )?;
        Ok(Self {
            node,
            robot_state,
            point_cloud,
            chunk_request,
            adapter,
            action_chunk,
            request_wake,
            adapter_wake,
            chunk_notify,
        })
    }

    /// Waits up to [`POLL`] for a chunk request's wake-up (returns early when notified).
    pub fn wait(&self) {
        let _ = self.request_wake.timed_wait(|_| {}, POLL);
        let _ = self.adapter_wake.try_wait(|_| {});
    }

    /// Publishes a chunk and notifies its event.
    pub fn publish(&self, chunk: &ActionChunk) -> anyhow::Result<()> {
        let s = port("action_chunk loan", self.action_chunk.loan_uninit())?;
        port("action_chunk send", s.write_payload(*chunk).send())?;
        let _ = self.chunk_notify.notify();
        Ok(())
    }
}

/// The sending side of the `adapter` service: what a trainer (or a supervisor holding the
/// trainer's package) uses to tell inference to load, roll back or unload an adapter. A
/// command's sample lives in this publisher's shared memory, so the announcer must outlive
/// the subscriber's receive: keep it open (a supervisor opens it once, before the robot runs)
/// or linger after the last send (`trainer announce`).
pub struct AdapterAnnouncer {
    _node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, AdapterCommand, ()>,
    notifier: Notifier<ipc::Service>,
    full: String,
}

impl AdapterAnnouncer {
    /// Opens the `adapter` service and its event under `prefix`.
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let node = port(
            "iceoryx2 node",
            NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>(),
        )?;
        let publisher = port(
            "adapter publisher",
            pubsub::<AdapterCommand>(&node, prefix, services::ADAPTER)?
                .publisher_builder()
                .create(),
        )?;
        let notifier = port(
            "adapter notifier",
            event(&node, prefix, services::ADAPTER)?
                .notifier_builder()
                .create(),
        )?;
        Ok(Self {
            _node: node,
            publisher,
            notifier,
            full: scoped(prefix, services::ADAPTER),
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
    ) -> anyhow::Result<usize> {
        let path_str = path
            .to_str()
            .ok_or_else(|| anyhow::anyhow!("{}: adapter path is not UTF-8", path.display()))?;
        let bytes = hex::decode(sha256_hex)?;
        let sha: [u8; 32] = bytes
            .as_slice()
            .try_into()
            .map_err(|_| anyhow::anyhow!("sha256 must be 32 bytes, got {}", bytes.len()))?;
        let mut cmd = AdapterCommand::load(path_str, version, sha).ok_or_else(|| {
            anyhow::anyhow!(
                "{path_str}: path longer than the {} bytes an announcement carries",
                shm_types::dims::PATH_CAPACITY
            )
        })?;
        cmd.header = shm_types::header::Header::new(
            u64::from(version),
            shm_types::clock::monotonic_now_ns(),
        );
        self.send(cmd)
    }

    /// Asks inference to drop its adapter and serve the base policy.
    pub fn unload(&self) -> anyhow::Result<usize> {
        let mut cmd =
            AdapterCommand::simple(shm_types::trainer_to_inference::AdapterAction::Unload);
        cmd.header = shm_types::header::Header::new(0, shm_types::clock::monotonic_now_ns());
        self.send(cmd)
    }

    /// Sends `cmd` and wakes the subscriber; how many subscribers it reached.
    pub fn send(&self, cmd: AdapterCommand) -> anyhow::Result<usize> {
        let delivered = self
            .publisher
            .send_copy(cmd)
            .map_err(|e| anyhow::anyhow!("{}: sending the command: {e:?}", self.full))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow::anyhow!("{}: notify: {e:?}", self.full))?;
        Ok(delivered)
    }
}
