//! The policy as a chunk source: the inference process's own serving core
//! ([`inference::server::Server`]: observation history, x0 from a seeded generator, the ODE,
//! the first executed row) over a policy package and optionally an adapter package.

use super::chunk_source::ChunkSource;
use anyhow::Context;
use inference::server::Server;
use policy::package::{AdapterPackage, PolicyPackage};
use policy::runner::{Adapter, PolicyRunner};
use shm_types::camera_to_inference::PointCloud;
use shm_types::clock::MonotonicClock;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use std::path::{Path, PathBuf};

/// Simulated inference latency of a chunk by default, ns (a 2-core CPU runs encoder + 4 ODE
/// steps in well under this).
pub const DEFAULT_POLICY_LATENCY_NS: u64 = 40_000_000;

/// The inference process's serving core as a chunk source.
pub struct PolicyChunkSource {
    server: Box<Server>,
    latency_ns: u64,
}

impl PolicyChunkSource {
    /// A source over a loaded runner.
    pub fn new(runner: PolicyRunner) -> Self {
        Self {
            server: Box::new(Server::new(runner, 0)),
            latency_ns: DEFAULT_POLICY_LATENCY_NS,
        }
    }

    /// Loads the policy package at `policy` and, when given, the adapter package at `adapter`
    /// (ONNX Runtime on `threads` intra-op threads per session).
    pub fn load(policy: &Path, adapter: Option<&Path>, threads: usize) -> anyhow::Result<Self> {
        policy::runtime::init()?;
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

    /// Guides each chunk by the one before it as `seam` says (the inference process's default
    /// unless set).
    pub fn with_seam(mut self, seam: inference::seam::SeamConfig) -> Self {
        self.server.set_seam(seam);
        self
    }

    /// Sets the simulated latency.
    pub fn with_latency_ns(mut self, latency_ns: u64) -> Self {
        self.latency_ns = latency_ns;
        self
    }

    /// The runner (ids, dims, adapter).
    pub fn runner(&self) -> &PolicyRunner {
        self.server.runner()
    }

    /// The runner, mutable (its encoder conditions training samples).
    pub fn runner_mut(&mut self) -> &mut PolicyRunner {
        self.server.runner_mut()
    }

    /// Swaps the adapter (None: the base policy alone); returns the previous one.
    pub fn swap_adapter(&mut self, adapter: Option<Adapter>) -> Option<Adapter> {
        self.server.runner_mut().swap_adapter(adapter)
    }
}

impl ChunkSource for PolicyChunkSource {
    fn reset(&mut self, seed: u64) {
        self.server.reset(seed);
    }

    fn push_state(&mut self, state: &RobotState) {
        self.server.history_mut().push_state(state);
    }

    fn push_cloud(&mut self, cloud: &PointCloud) {
        self.server.history_mut().push_cloud(cloud);
    }

    fn answer(&mut self, request: &ChunkRequest, out: &mut ActionChunk) -> anyhow::Result<()> {
        // Exactly as the inference process answers (observation, x0, ODE, first row); only
        // the latency is the simulated one.
        self.server.handle_request(request, &MonotonicClock, out)?;
        out.latency_us = (self.latency_ns / 1000) as u32;
        Ok(())
    }

    fn latency_ns(&self) -> u64 {
        self.latency_ns
    }
}

/// The command-line options naming a policy package and its task (`--policy`, `--task`), for
/// the tools that run the policy on the grid.
#[derive(Clone, Debug, clap::Args)]
pub struct PolicyTaskArgs {
    /// Base policy package folder.
    #[arg(long)]
    pub policy: PathBuf,
    /// Task name.
    #[arg(long, default_value = "pick-place")]
    pub task: String,
    /// Seam guidance, as the inference process takes it.
    #[command(flatten)]
    pub seam: inference::seam::SeamArgs,
}

impl PolicyTaskArgs {
    /// The task's geometry, as the paper sets it.
    pub fn geometry(&self) -> anyhow::Result<tabletop::task::TaskGeometry> {
        let kind = tabletop::task::TaskKind::from_name(&self.task)
            .ok_or_else(|| anyhow::anyhow!("unknown task {:?}", self.task))?;
        Ok(tabletop::task::TaskGeometry::paper(kind))
    }

    /// The base policy as a chunk source (one ONNX Runtime thread), guided as `--seam-guide`
    /// says.
    pub fn source(&self) -> anyhow::Result<PolicyChunkSource> {
        Ok(PolicyChunkSource::load(&self.policy, None, 1)?.with_seam(self.seam.config()))
    }
}
