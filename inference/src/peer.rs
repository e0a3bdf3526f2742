//! The other side of the inference process's ports, as rt-loop, the camera and the trainer
//! use them: publishers of robot states, point clouds, chunk requests and adapter commands, and
//! the action-chunk and status subscribers. For tests, benchmarks and tools.

use shm_types::bus::{self, BusNode, Listener, Notifier, Publisher, Signals, Subscriber};
use shm_types::camera_to_inference::PointCloud;
use shm_types::clock::monotonic_now_ns;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::inference_to_tools::InferenceStatus;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::trainer_to_inference::AdapterCommand;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// A scripted peer of the inference process.
pub struct Peer {
    _node: BusNode,
    robot_state: Publisher<RobotState>,
    point_cloud: Publisher<PointCloud>,
    chunk_request: Publisher<ChunkRequest>,
    adapter: Publisher<AdapterCommand>,
    action_chunk: Subscriber<ActionChunk>,
    status: Subscriber<InferenceStatus>,
    request_notify: Notifier,
    adapter_notify: Notifier,
    chunk_wake: Listener,
    adapter_seq: Cell<u64>,
}

fn port<T, E: std::fmt::Debug>(what: &str, r: Result<T, E>) -> anyhow::Result<T> {
    r.map_err(|e| anyhow::anyhow!("{what}: {e:?}"))
}

impl Peer {
    /// Opens the peer's ports under `prefix`.
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let node = bus::node(Signals::Handled)?;
        Ok(Self {
            robot_state: bus::ROBOT_STATE.publisher(&node, prefix)?,
            point_cloud: bus::POINT_CLOUD.publisher(&node, prefix)?,
            chunk_request: bus::CHUNK_REQUEST.publisher(&node, prefix)?,
            adapter: bus::ADAPTER.publisher(&node, prefix)?,
            action_chunk: bus::ACTION_CHUNK.subscriber(&node, prefix)?,
            status: bus::INFERENCE_STATUS.subscriber(&node, prefix)?,
            request_notify: bus::CHUNK_REQUEST_WAKE.notifier(&node, prefix)?,
            adapter_notify: bus::ADAPTER_WAKE.notifier(&node, prefix)?,
            chunk_wake: bus::ACTION_CHUNK_WAKE.listener(&node, prefix)?,
            adapter_seq: Cell::new(0),
            _node: node,
        })
    }

    /// The newest status sample inference published since the last call, if any.
    pub fn latest_status(&self) -> anyhow::Result<Option<InferenceStatus>> {
        let mut newest = None;
        while let Some(s) = port("inference_status receive", self.status.receive())? {
            newest = Some(*s);
        }
        Ok(newest)
    }

    /// Publishes a robot state.
    pub fn robot_state(&self, s: &RobotState) -> anyhow::Result<()> {
        port("robot_state send", self.robot_state.send_copy(*s))?;
        Ok(())
    }

    /// Publishes a point cloud.
    pub fn point_cloud(&self, c: &PointCloud) -> anyhow::Result<()> {
        let s = port("point_cloud loan", self.point_cloud.loan_uninit())?;
        port("point_cloud send", s.write_payload(*c).send())?;
        Ok(())
    }

    /// Publishes a chunk request and wakes the inference process.
    pub fn request(&self, r: &ChunkRequest) -> anyhow::Result<()> {
        port("chunk_request send", self.chunk_request.send_copy(*r))?;
        let _ = self.request_notify.notify();
        Ok(())
    }

    /// Publishes an adapter command (stamping its header with this build's layout, the next
    /// sequence number and the time) and wakes the inference process.
    pub fn adapter(&self, c: &AdapterCommand) -> anyhow::Result<()> {
        let seq = self.adapter_seq.get() + 1;
        self.adapter_seq.set(seq);
        let mut c = *c;
        c.header = Header::new(seq, monotonic_now_ns());
        port("adapter send", self.adapter.send_copy(c))?;
        let _ = self.adapter_notify.notify();
        Ok(())
    }

    /// The next chunk, waiting up to `timeout` (woken by the chunk event, polling every ms).
    pub fn next_chunk(&self, timeout: Duration) -> anyhow::Result<Option<ActionChunk>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = port("action_chunk receive", self.action_chunk.receive())? {
                return Ok(Some(*s));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let _ = self
                .chunk_wake
                .timed_wait(|_| {}, (deadline - now).min(Duration::from_millis(1)));
        }
    }

    /// A chunk if one is waiting (never blocks).
    pub fn try_chunk(&self) -> anyhow::Result<Option<ActionChunk>> {
        Ok(port("action_chunk receive", self.action_chunk.receive())?.map(|s| *s))
    }
}
