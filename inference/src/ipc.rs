//! The iceoryx2 edge of the inference process: subscribers for `robot_state`, `point_cloud`,
//! `chunk_request` and `adapter`, the `action_chunk` and `inference_status` publishers, and the
//! events that wake each side (notifying is optional, a poll every [`POLL`] covers a peer that
//! does not). Every service comes from the registry, [`shm_types::bus`].

use shm_types::bus::{self, BusError, BusNode, Listener, Notifier, Publisher, Signals, Subscriber};
use shm_types::camera_to_inference::PointCloud;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::inference_to_tools::InferenceStatus;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::trainer_to_inference::AdapterCommand;
use std::time::Duration;

/// Longest wait for a wake-up before the inputs are polled anyway.
pub const POLL: Duration = Duration::from_millis(1);

/// The ports of the inference process.
pub struct Ports {
    /// The node.
    pub node: BusNode,
    /// Robot states from rt-loop.
    pub robot_state: Subscriber<RobotState>,
    /// Point clouds from the camera or scene simulator.
    pub point_cloud: Subscriber<PointCloud>,
    /// Chunk requests from rt-loop.
    pub chunk_request: Subscriber<ChunkRequest>,
    /// Adapter commands.
    pub adapter: Subscriber<AdapterCommand>,
    /// Action chunks to rt-loop.
    pub action_chunk: Publisher<ActionChunk>,
    /// Readiness and serving statistics to tools.
    pub status: Publisher<InferenceStatus>,
    /// Wake-ups for chunk requests.
    pub request_wake: Listener,
    /// Wake-ups for adapter commands.
    pub adapter_wake: Listener,
    /// Tells rt-loop a chunk was published.
    pub chunk_notify: Notifier,
}

impl Ports {
    /// Opens every port under the service-name `prefix`.
    pub fn open(prefix: &str) -> Result<Self, BusError> {
        let node = bus::node(Signals::Handled)?;
        Ok(Self {
            robot_state: bus::ROBOT_STATE.subscriber(&node, prefix)?,
            point_cloud: bus::POINT_CLOUD.subscriber(&node, prefix)?,
            chunk_request: bus::CHUNK_REQUEST.subscriber(&node, prefix)?,
            adapter: bus::ADAPTER.subscriber(&node, prefix)?,
            action_chunk: bus::ACTION_CHUNK.publisher(&node, prefix)?,
            status: bus::INFERENCE_STATUS.publisher(&node, prefix)?,
            request_wake: bus::CHUNK_REQUEST_WAKE.listener(&node, prefix)?,
            adapter_wake: bus::ADAPTER_WAKE.listener(&node, prefix)?,
            chunk_notify: bus::ACTION_CHUNK_WAKE.notifier(&node, prefix)?,
            node,
        })
    }

    /// Waits up to [`POLL`] for a chunk request's wake-up (returns early when notified).
    pub fn wait(&self) {
        let _ = self.request_wake.timed_wait(|_| {}, POLL);
        let _ = self.adapter_wake.try_wait(|_| {});
    }

    /// Publishes a chunk and notifies its event.
    pub fn publish(&self, chunk: &ActionChunk) -> anyhow::Result<()> {
        let s = self
            .action_chunk
            .loan_uninit()
            .map_err(|e| anyhow::anyhow!("action_chunk loan: {e:?}"))?;
        s.write_payload(*chunk)
            .send()
            .map_err(|e| anyhow::anyhow!("action_chunk send: {e:?}"))?;
        let _ = self.chunk_notify.notify();
        Ok(())
    }

    /// Publishes a status sample (a lost one is replaced by the next).
    pub fn publish_status(&self, status: &InferenceStatus) {
        let _ = self.status.send_copy(*status);
    }
}
