//! The demo's subscriptions to the stack's own reports: rt-loop's `telemetry` and inference's
//! `inference_status` (readiness and serving statistics), for the status line, the report and
//! the story's waits. Both through the registry, [`shm_types::bus`].

use shm_types::bus::{self, BusError, BusNode, Signals, Subscriber};
use shm_types::inference_to_tools::{InferenceStatus, ServingState};
use shm_types::rt_to_tools::Telemetry;
use std::time::{Duration, Instant};

/// Subscribers to `telemetry` and `inference_status` under the run's service prefix.
pub struct TelemetryTap {
    _node: BusNode,
    telemetry: Subscriber<Telemetry>,
    inference: Subscriber<InferenceStatus>,
    /// The newest inference status received.
    pub inference_status: Option<InferenceStatus>,
    /// Samples rejected (another layout version).
    pub rejected: u64,
}

/// How waiting for inference's readiness ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Readiness {
    /// Inference published its first `Serving` status.
    Ready,
    /// The process ended (or published `Stopped`) before that.
    Ended,
    /// The deadline passed.
    TimedOut,
    /// The run is stopping.
    Stopped,
}

impl TelemetryTap {
    /// Subscribes (creating the services if their publishers have not yet). Open it before the
    /// processes start: a subscriber sees only what is published after it connects.
    pub fn open(prefix: &str) -> Result<Self, BusError> {
        let node = bus::node(Signals::Ignored)?;
        Ok(Self {
            telemetry: bus::TELEMETRY.subscriber(&node, prefix)?,
            inference: bus::INFERENCE_STATUS.subscriber(&node, prefix)?,
            _node: node,
            inference_status: None,
            rejected: 0,
        })
    }

    /// Every telemetry sample received since the last call, oldest first; the newest inference
    /// status is kept in [`Self::inference_status`].
    pub fn drain(&mut self) -> Vec<Telemetry> {
        let mut v = Vec::new();
        while let Ok(Some(s)) = self.telemetry.receive() {
            if s.header.is_current() {
                v.push(*s);
            } else {
                self.rejected += 1;
            }
        }
        self.drain_inference();
        v
    }

    fn drain_inference(&mut self) {
        while let Ok(Some(s)) = self.inference.receive() {
            if s.header.is_current() {
                self.inference_status = Some(*s);
            } else {
                self.rejected += 1;
            }
        }
    }

    /// Waits until inference reports that it serves, `alive` turns false, `stopped` turns true
    /// or `timeout` passes, polling every 10 ms.
    pub fn wait_ready(
        &mut self,
        timeout: Duration,
        alive: &mut dyn FnMut() -> bool,
        stopped: &dyn Fn() -> bool,
    ) -> Readiness {
        let deadline = Instant::now() + timeout;
        loop {
            self.drain_inference();
            match self.inference_status.and_then(|s| s.serving_state()) {
                Some(ServingState::Serving) => return Readiness::Ready,
                Some(ServingState::Stopped) => return Readiness::Ended,
                None => {}
            }
            if stopped() {
                return Readiness::Stopped;
            }
            if !alive() {
                return Readiness::Ended;
            }
            if Instant::now() >= deadline {
                return Readiness::TimedOut;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}
