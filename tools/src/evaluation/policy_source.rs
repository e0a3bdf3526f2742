//! The policy as a chunk source: [`inference::runner::PolicyRunner`] (base package, optionally
//! an adapter package) over the inference process's own observation history, with x0 drawn
//! per chunk from a seeded generator, exactly as the inference server answers a request.

use super::chunk_source::ChunkSource;
use anyhow::Context;
use inference::observation::ObservationHistory;
use inference::package::{AdapterPackage, PolicyPackage};
use inference::runner::{Adapter, ChunkMatrix, Observation, PolicyRunner, Sample};
use inference::server::{draw_x0, fill_chunk, first_executed_row};
use rand::SeedableRng;
use rand::rngs::StdRng;
use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS};
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use std::path::Path;

/// Simulated inference latency of a chunk by default, ns (a 2-core CPU runs encoder + 4 ODE
/// steps in well under this).
pub const DEFAULT_POLICY_LATENCY_NS: u64 = 40_000_000;

/// The policy runner as a chunk source.
pub struct PolicyChunkSource {
    runner: PolicyRunner,
    history: Box<ObservationHistory>,
    obs: Observation,
    sample: Sample,
    x0: ChunkMatrix,
    rng: StdRng,
    latency_ns: u64,
}

impl PolicyChunkSource {
    /// A source over a loaded runner.
    pub fn new(runner: PolicyRunner) -> Self {
        let m = runner.dims().points_per_frame;
        Self {
            runner,
            history: Box::new(ObservationHistory::new()),
            obs: Observation::zeros(m),
            sample: Sample::default(),
            x0: [[0.0; ACTION_DIM]; H_PRED],
            rng: StdRng::seed_from_u64(0),
            latency_ns: DEFAULT_POLICY_LATENCY_NS,
        }
    }

    /// Loads the policy package at `policy` and, when given, the adapter package at `adapter`
    /// (ONNX Runtime on `threads` intra-op threads per session).
    pub fn load(policy: &Path, adapter: Option<&Path>, threads: usize) -> anyhow::Result<Self> {
        inference::runtime::init()?;
        let pkg = PolicyPackage::load(policy)
            .with_context(|| format!("loading policy package {}", policy.display()))?;
        let mut runner = PolicyRunner::new(&pkg, threads)?;
        if let Some(dir) = adapter {
            let apkg = AdapterPackage::load(dir)
                .with_context(|| format!("loading adapter package {}", dir.display()))?;
            let a = Adapter::new(&apkg, runner.dims(), threads)?;
            runner.swap_adapter(Some(a));
        }
        Ok(Self::new(runner))
    }

    /// Sets the simulated latency.
    pub fn with_latency_ns(mut self, latency_ns: u64) -> Self {
        self.latency_ns = latency_ns;
        self
    }

    /// The runner (ids, dims, adapter).
    pub fn runner(&self) -> &PolicyRunner {
        &self.runner
    }

    /// The runner, mutable (its encoder conditions training samples).
    pub fn runner_mut(&mut self) -> &mut PolicyRunner {
        &mut self.runner
    }

    /// Swaps the adapter (None: the base policy alone); returns the previous one.
    pub fn swap_adapter(&mut self, adapter: Option<Adapter>) -> Option<Adapter> {
        self.runner.swap_adapter(adapter)
    }
}

impl ChunkSource for PolicyChunkSource {
    fn reset(&mut self, seed: u64) {
        *self.history = ObservationHistory::new();
        self.rng = StdRng::seed_from_u64(seed);
    }

    fn push_state(&mut self, state: &RobotState) {
        self.history.push_state(state);
    }

    fn push_cloud(&mut self, cloud: &PointCloud) {
        self.history.push_cloud(cloud);
    }

    fn answer(&mut self, request: &ChunkRequest, out: &mut ActionChunk) -> anyhow::Result<()> {
        let stamp = if request.observation_stamp_ns == 0 {
            u64::MAX
        } else {
            request.observation_stamp_ns
        };
        self.history.build(stamp, &mut self.obs)?;
        draw_x0(&mut self.rng, &mut self.x0);
        self.runner.sample(&self.obs, &self.x0, &mut self.sample)?;
        fill_chunk(&self.sample, &self.x0, self.runner.policy_id(), out)?;
        out.request_seq = request.request_seq;
        out.start_stamp_ns = request.start_stamp_ns;
        out.first_index = first_executed_row(request.start_stamp_ns, self.obs.stamps_ns[0]);
        out.observation_stamp_ns = self.obs.stamps_ns[K_OBS - 1];
        out.latency_us = (self.latency_ns / 1000) as u32;
        Ok(())
    }

    fn latency_ns(&self) -> u64 {
        self.latency_ns
    }
}
