//! The loop's iceoryx2 ports: `robot_state` (every cycle), `chunk_request`, `telemetry`
//! published; `action_chunk` subscribed, each opened through the registry `shm_types::bus`
//! under an optional prefix. All ports are created before the first cycle.
//!
//! Receiving a chunk does not allocate, so the subscriber is polled in the loop itself. An
//! iceoryx2 0.10 publisher allocates a reference-counted handle for every sample it loans,
//! so the loop does not publish itself: it pushes each payload into a lock-free SPSC queue
//! (heapless) and a publisher thread, which owns the publishers, sends them within about half
//! a millisecond. A full queue drops the payload and counts it; the loop never waits.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use heapless::spsc::{Consumer, Producer, Queue};
use shm_types::bus::{self, BusNode, Signals, Subscriber};
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::rt_to_tools::Telemetry;

/// Capacity of the robot-state queue to the publisher thread.
pub const STATE_QUEUE: usize = 64;
/// Capacity of the request and telemetry queues.
pub const EVENT_QUEUE: usize = 16;
/// How often the publisher thread looks for payloads.
pub const PUBLISH_POLL: Duration = Duration::from_micros(500);

/// The loop's ports.
pub struct LoopPorts {
    _node: BusNode,
    action_chunk: Subscriber<ActionChunk>,
    robot_state: Producer<'static, RobotState>,
    chunk_request: Producer<'static, ChunkRequest>,
    telemetry: Producer<'static, Telemetry>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<u64>>,
    /// Receive calls that failed (the loop goes on).
    pub errors: u64,
    /// Payloads dropped because the publisher thread fell behind.
    pub publish_drops: u64,
    /// Chunks received with another layout version.
    pub foreign_layout: u64,
}

/// A queue that lives as long as the process (a few KiB, made once per loop).
fn leaked<T, const N: usize>() -> (Producer<'static, T>, Consumer<'static, T>) {
    Box::leak(Box::new(Queue::<T, N>::new())).split()
}

struct PublisherSide {
    robot_state: Consumer<'static, RobotState>,
    chunk_request: Consumer<'static, ChunkRequest>,
    telemetry: Consumer<'static, Telemetry>,
}

fn run_publisher(
    prefix: String,
    mut q: PublisherSide,
    stop: Arc<AtomicBool>,
    ready: std::sync::mpsc::Sender<anyhow::Result<()>>,
) -> u64 {
    let setup = (|| -> anyhow::Result<_> {
        let node = bus::node(Signals::Handled)?;
        let state = bus::ROBOT_STATE.publisher(&node, &prefix)?;
        let request = bus::CHUNK_REQUEST.publisher(&node, &prefix)?;
        let telemetry = bus::TELEMETRY.publisher(&node, &prefix)?;
        Ok((node, state, request, telemetry))
    })();
    let (_node, state, request, telemetry) = match setup {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return 0;
        }
    };
    let mut errors = 0u64;
    loop {
        let stopping = stop.load(Ordering::Acquire);
        while let Some(r) = q.chunk_request.dequeue() {
            errors += request.send_copy(r).is_err() as u64;
        }
        while let Some(s) = q.robot_state.dequeue() {
            errors += state.send_copy(s).is_err() as u64;
        }
        while let Some(t) = q.telemetry.dequeue() {
            errors += telemetry.send_copy(t).is_err() as u64;
        }
        if stopping {
            return errors;
        }
        std::thread::sleep(PUBLISH_POLL);
    }
}

impl LoopPorts {
    /// Opens (or creates) the services under `prefix`, subscribes to chunks and starts the
    /// publisher thread.
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let node = bus::node(Signals::Handled)?;
        let action_chunk = bus::ACTION_CHUNK.subscriber(&node, prefix)?;
        let (robot_state, state_rx) = leaked::<RobotState, STATE_QUEUE>();
        let (chunk_request, request_rx) = leaked::<ChunkRequest, EVENT_QUEUE>();
        let (telemetry, telemetry_rx) = leaked::<Telemetry, EVENT_QUEUE>();
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let side = PublisherSide {
            robot_state: state_rx,
            chunk_request: request_rx,
            telemetry: telemetry_rx,
        };
        let (p, s) = (prefix.to_owned(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("publisher".into())
            .spawn(move || run_publisher(p, side, s, ready_tx))?;
        ready_rx
            .recv()
            .map_err(|_| anyhow::anyhow!("publisher thread died"))??;
        Ok(Self {
            _node: node,
            action_chunk,
            robot_state,
            chunk_request,
            telemetry,
            stop,
            thread: Some(thread),
            errors: 0,
            publish_drops: 0,
            foreign_layout: 0,
        })
    }

    /// Queues the robot state for publication.
    pub fn publish_robot_state(&mut self, state: &RobotState) {
        if self.robot_state.enqueue(*state).is_err() {
            self.publish_drops += 1;
        }
    }

    /// Queues a chunk request for publication.
    pub fn publish_chunk_request(&mut self, request: &ChunkRequest) {
        if self.chunk_request.enqueue(*request).is_err() {
            self.publish_drops += 1;
        }
    }

    /// Queues telemetry for publication.
    pub fn publish_telemetry(&mut self, telemetry: &Telemetry) {
        if self.telemetry.enqueue(*telemetry).is_err() {
            self.publish_drops += 1;
        }
    }

    /// Takes every chunk waiting and keeps the newest of the current layout in `out`; returns
    /// whether one was received.
    pub fn receive_chunk(&mut self, out: &mut ActionChunk) -> bool {
        let mut got = false;
        loop {
            match self.action_chunk.receive() {
                Ok(Some(sample)) => {
                    if sample.payload().header.is_current() {
                        *out = *sample.payload();
                        got = true;
                    } else {
                        self.foreign_layout += 1;
                    }
                }
                Ok(None) => return got,
                Err(_) => {
                    self.errors += 1;
                    return got;
                }
            }
        }
    }
}

impl Drop for LoopPorts {
    fn drop(&mut self) {
        // The publisher thread sends what is queued, then ends.
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
