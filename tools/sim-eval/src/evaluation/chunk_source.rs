//! Where a rollout's action chunks come from: the policy (observation history → chunk), or a
//! scripted source for tests and baselines.
//!
//! A source sees what the inference process sees: every robot state rt-loop publishes (each
//! 8 ms cycle), every point cloud the camera publishes (10 Hz), and chunk requests. It answers
//! a request with the chunk for the request's start stamp; the rollout delivers it after
//! [`ChunkSource::latency_ns`] of simulated time.

use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::{ACTION_DIM, ACTION_PERIOD_NS, H_PRED};
use shm_types::inference_to_rt::{ActionChunk, WireAction};
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use tabletop::expert::{Style, home_pose, plan};
use tabletop::task::{Placement, TaskGeometry};
use tabletop::trajectory::Trajectory;

/// A producer of action chunks.
pub trait ChunkSource {
    /// Starts a new episode: forgets the observation history; `seed` seeds any noise (x0).
    fn reset(&mut self, seed: u64);
    /// A robot state published by the control loop.
    fn push_state(&mut self, state: &RobotState);
    /// A point cloud published by the camera.
    fn push_cloud(&mut self, cloud: &PointCloud);
    /// Answers `request` into `out` (actions, x0, ids, gate; `request_seq`, `start_stamp_ns`
    /// and `observation_stamp_ns` filled in). On error nothing is sent.
    fn answer(&mut self, request: &ChunkRequest, out: &mut ActionChunk) -> anyhow::Result<()>;
    /// Simulated time from a request to its chunk's arrival, ns.
    fn latency_ns(&self) -> u64;
}

/// A chunk with no actions yet (all fields zero), for preallocation.
pub fn empty_chunk() -> ActionChunk {
    ActionChunk {
        header: shm_types::header::Header::new(0, 0),
        ..ActionChunk::default()
    }
}

/// The scripted expert as a chunk source: each chunk samples the expert's trajectory (planned
/// once from the true object pose, with the given style) at the chunk's 10 Hz action stamps.
/// With aiming errors in the style it is a policy that misses in a known way, which is what
/// the teacher corrects; with the nominal style it succeeds.
#[derive(Clone, Debug)]
pub struct ExpertChunkSource {
    trajectory: Trajectory,
    latency_ns: u64,
    last_cloud_ns: u64,
}

impl ExpertChunkSource {
    /// The expert for a task at a placement, starting from the home pose.
    pub fn new(geometry: &TaskGeometry, placement: &Placement, style: &Style) -> Self {
        Self {
            trajectory: plan(geometry, placement, &home_pose(), style),
            latency_ns: 20_000_000,
            last_cloud_ns: 0,
        }
    }

    /// Sets the simulated latency (20 ms by default).
    pub fn with_latency_ns(mut self, latency_ns: u64) -> Self {
        self.latency_ns = latency_ns;
        self
    }

    /// The trajectory it follows.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
}

impl ChunkSource for ExpertChunkSource {
    fn reset(&mut self, _seed: u64) {
        self.last_cloud_ns = 0;
    }

    fn push_state(&mut self, _state: &RobotState) {}

    fn push_cloud(&mut self, cloud: &PointCloud) {
        self.last_cloud_ns = cloud.header.stamp_ns;
    }

    fn answer(&mut self, request: &ChunkRequest, out: &mut ActionChunk) -> anyhow::Result<()> {
        for (i, w) in out.actions.iter_mut().enumerate() {
            let t = request.start_stamp_ns + i as u64 * ACTION_PERIOD_NS;
            *w = WireAction::from_action(&self.trajectory.sample(t as f64 * 1e-9));
        }
        out.x0 = [[0.0; ACTION_DIM]; H_PRED];
        out.request_seq = request.request_seq;
        out.start_stamp_ns = request.start_stamp_ns;
        out.observation_stamp_ns = self.last_cloud_ns;
        out.policy_id = 0;
        out.adapter_id = 0;
        out.adapter_version = 0;
        out.gate_open = 0;
        out.gate_alpha = 0.0;
        Ok(())
    }

    fn latency_ns(&self) -> u64 {
        self.latency_ns
    }
}
