//! The in-process policy runner: encoder, trunk, base head, and optionally an adapter's merged
//! head and gate, each an ONNX Runtime session on preallocated, bound tensors.
//!
//! [`PolicyRunner::sample`] is the whole chunk: encode the observation once, run the gate once,
//! then N Euler steps `x_{n+1} = x_n + (1/N)·f(x_n, n/N, 1/N, c)` with the merged head when the
//! gate is open and the base head otherwise, and denormalise. The evaluation, the trainer and
//! the inference process all call this same code.

use crate::bound_session::{BoundSession, Port};
use crate::package::{AdapterPackage, PolicyDims, PolicyPackage};
use crate::seam_guide::{SeamGuide, pin_chunk};
pub use crate::trunk_sessions::GraphForm;
use crate::trunk_sessions::TrunkSessions;
use anyhow::{Context, bail, ensure};
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, MAX_ODE_STEPS, PROPRIO_DIM};
use shm_types::normalization::Normalizer;

/// One chunk's starting noise or result: H rows of the 10-D policy vector.
pub type ChunkMatrix = [[f32; ACTION_DIM]; H_PRED];

/// An observation in data units: K frames (oldest first, 0.1 s apart), each `M` downsampled
/// points (m, base frame) and a proprio vector (`Action::to_policy` of the TCP pose and gripper).
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// `K · M` points, frame-major, oldest frame first.
    pub points: Vec<[f32; 3]>,
    /// Proprio per frame, oldest first.
    pub proprio: [[f32; PROPRIO_DIM]; K_OBS],
    /// Stamp of each frame, ns (the point cloud's; the proprio is the robot state nearest it).
    pub stamps_ns: [u64; K_OBS],
}

impl Observation {
    /// An all-zero observation with room for `points_per_frame` points per frame.
    pub fn zeros(points_per_frame: usize) -> Self {
        Self {
            points: vec![[0.0; 3]; K_OBS * points_per_frame],
            proprio: [[0.0; PROPRIO_DIM]; K_OBS],
            stamps_ns: [0; K_OBS],
        }
    }
}

/// How the gate is used for one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateMode {
    /// Run the gate and threshold α (the run-time behaviour).
    Auto,
    /// Use the adapter's head whatever α is (probe runs, training stage 1).
    ForceOpen,
    /// Use the base head whatever α is.
    ForceClosed,
}

/// The result of one chunk.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Final ODE state, normalised policy space.
    pub x_final: ChunkMatrix,
    /// The actions, denormalised policy space (the chunk's a_base).
    pub actions: ChunkMatrix,
    /// Gate α (0 without an adapter).
    pub alpha: f32,
    /// Whether the adapter's head was used.
    pub gate_open: bool,
    /// Id of the adapter loaded (0 when none).
    pub adapter_id: u64,
    /// Version of the adapter loaded (0 when none).
    pub adapter_version: u32,
    /// Largest |velocity| component over all steps (normalised units per unit flow time).
    pub max_abs_velocity: f32,
}

impl Default for Sample {
    fn default() -> Self {
        Self {
            x_final: [[0.0; ACTION_DIM]; H_PRED],
            actions: [[0.0; ACTION_DIM]; H_PRED],
            alpha: 0.0,
            gate_open: false,
            adapter_id: 0,
            adapter_version: 0,
            max_abs_velocity: 0.0,
        }
    }
}

/// An adapter's sessions: the LoRA-merged head and the gate.
pub struct Adapter {
    /// The package's id (first 8 bytes of its manifest sha256).
    pub id: u64,
    /// Its version.
    pub version: u32,
    /// sha256 of its `adapter.toml`.
    pub sha256: String,
    /// Gate threshold on α.
    pub threshold: f32,
    head: BoundSession,
    gate: BoundSession,
}

fn head_ports(d: &PolicyDims) -> (Vec<Port>, Vec<Port>) {
    (
        vec![Port::new("hidden", &[1, d.horizon, d.hidden_dim])],
        vec![Port::new("velocity", &[1, d.horizon, d.action_dim])],
    )
}

impl Adapter {
    /// Sessions over an (already hash-verified) adapter package, with the graphs' inputs and
    /// outputs checked against the policy's dimensions; in the runner's form
    /// ([`GraphForm::FAST`]).
    pub fn new(pkg: &AdapterPackage, dims: &PolicyDims, threads: usize) -> anyhow::Result<Self> {
        Self::with_form(pkg, dims, threads, GraphForm::FAST)
    }

    /// As [`Adapter::new`], its graphs in `form`.
    pub fn with_form(
        pkg: &AdapterPackage,
        dims: &PolicyDims,
        threads: usize,
        form: GraphForm,
    ) -> anyhow::Result<Self> {
        let (hi, ho) = head_ports(dims);
        let head_graph = form.graph(&pkg.head, "adapter head.onnx")?;
        let head = BoundSession::new("adapter head.onnx", &head_graph, threads, &hi, &ho)?;
        let gate_graph = form.graph(&pkg.gate, "adapter gate.onnx")?;
        let gate = BoundSession::new(
            "adapter gate.onnx",
            &gate_graph,
            threads,
            &[Port::new("cond", &[1, dims.cond_tokens, dims.cond_dim])],
            &[Port::new("alpha", &[1, 1])],
        )?;
        Ok(Self {
            id: pkg.id(),
            version: pkg.manifest.version,
            sha256: pkg.sha256.clone(),
            threshold: pkg.manifest.gate_threshold,
            head,
            gate,
        })
    }
}

/// The policy in ONNX Runtime, with an optional adapter.
pub struct PolicyRunner {
    dims: PolicyDims,
    ode_steps: usize,
    policy_id: u64,
    policy_sha256: String,
    action_norm: Normalizer<ACTION_DIM>,
    proprio_norm: Normalizer<PROPRIO_DIM>,
    point_norm: Normalizer<3>,
    encoder: BoundSession,
    trunk: TrunkSessions,
    head: BoundSession,
    adapter: Option<Adapter>,
}

fn normalizer<const D: usize>(
    what: &str,
    min: &[f32],
    max: &[f32],
) -> anyhow::Result<Normalizer<D>> {
    let (Ok(min), Ok(max)) = (<[f32; D]>::try_from(min), <[f32; D]>::try_from(max)) else {
        bail!("normalization {what}: need {D} values per bound");
    };
    Normalizer::new(min, max)
        .with_context(|| format!("normalization {what}: bounds must be finite with min <= max"))
}

impl PolicyRunner {
    /// Sessions over a verified policy package, each graph's inputs and outputs checked against
    /// the manifest's dimensions; `threads` intra-op threads per session. The trunk runs split
    /// ([`crate::trunk_split`]): the condition's part once per chunk; GELU and attention run as
    /// fused operators ([`crate::fusion`]).
    pub fn new(pkg: &PolicyPackage, threads: usize) -> anyhow::Result<Self> {
        Self::with_form(pkg, threads, GraphForm::FAST)
    }

    /// As [`PolicyRunner::new`], the graphs in `form`: [`GraphForm::AS_PACKAGED`] is the
    /// baseline the fast form is measured and checked against.
    pub fn with_form(pkg: &PolicyPackage, threads: usize, form: GraphForm) -> anyhow::Result<Self> {
        let m = &pkg.manifest;
        let d = m.dims;
        ensure!(
            d.proprio_dim == PROPRIO_DIM,
            "policy proprio_dim {} differs from this build's {PROPRIO_DIM}",
            d.proprio_dim
        );
        let n = &m.normalization;
        let encoder = BoundSession::new(
            "encoder.onnx",
            &pkg.encoder,
            threads,
            &[
                Port::new("points", &[1, d.obs_frames, d.points_per_frame, 3]),
                Port::new("proprio", &[1, d.obs_frames, d.proprio_dim]),
            ],
            &[Port::new("cond", &[1, d.cond_tokens, d.cond_dim])],
        )?;
        let mut trunk = TrunkSessions::new(&pkg.trunk, &d, threads, form)?;
        trunk.set_ode_steps(m.ode_steps)?;
        let (hi, ho) = head_ports(&d);
        let head_graph = form.graph(&pkg.head, "head.onnx")?;
        let head = BoundSession::new("head.onnx", &head_graph, threads, &hi, &ho)?;
        Ok(Self {
            dims: d,
            ode_steps: m.ode_steps,
            policy_id: pkg.id(),
            policy_sha256: pkg.sha256.clone(),
            action_norm: normalizer("action", &n.action_min, &n.action_max)?,
            proprio_norm: normalizer("proprio", &n.proprio_min, &n.proprio_max)?,
            point_norm: normalizer("point", &n.point_min, &n.point_max)?,
            encoder,
            trunk,
            head,
            adapter: None,
        })
    }

    /// The policy's dimensions.
    pub fn dims(&self) -> &PolicyDims {
        &self.dims
    }

    /// The policy package's id.
    pub fn policy_id(&self) -> u64 {
        self.policy_id
    }

    /// sha256 of the policy's `policy.toml`.
    pub fn policy_sha256(&self) -> &str {
        &self.policy_sha256
    }

    /// Number of Euler steps N.
    pub fn ode_steps(&self) -> usize {
        self.ode_steps
    }

    /// Sets N (1..=10).
    pub fn set_ode_steps(&mut self, n: usize) -> anyhow::Result<()> {
        ensure!(
            (1..=MAX_ODE_STEPS).contains(&n),
            "ode steps {n} outside 1..={MAX_ODE_STEPS}"
        );
        self.trunk.set_ode_steps(n)?;
        self.ode_steps = n;
        Ok(())
    }

    /// The adapter loaded, if any.
    pub fn adapter(&self) -> Option<&Adapter> {
        self.adapter.as_ref()
    }

    /// Installs `adapter` (or none) and returns the one it replaces. Takes effect at the next
    /// sample; nothing is loaded or checked here.
    pub fn swap_adapter(&mut self, adapter: Option<Adapter>) -> Option<Adapter> {
        std::mem::replace(&mut self.adapter, adapter)
    }

    /// The action normaliser.
    pub fn action_normalizer(&self) -> &Normalizer<ACTION_DIM> {
        &self.action_norm
    }

    /// Runs the encoder on an observation in data units (normalised here) and returns the
    /// condition tokens `cond[T · D_c]`.
    pub fn encode(&mut self, obs: &Observation) -> anyhow::Result<&[f32]> {
        let (k, m) = (self.dims.obs_frames, self.dims.points_per_frame);
        ensure!(
            obs.points.len() == k * m,
            "observation has {} points, the policy needs {} ({k} frames of {m})",
            obs.points.len(),
            k * m
        );
        let pts = self.encoder.input_mut(0);
        for (dst, p) in pts.chunks_exact_mut(3).zip(obs.points.iter()) {
            dst.copy_from_slice(&self.point_norm.normalize(p));
        }
        let pro = self.encoder.input_mut(1);
        for (dst, p) in pro.chunks_exact_mut(PROPRIO_DIM).zip(obs.proprio.iter()) {
            dst.copy_from_slice(&self.proprio_norm.normalize(p));
        }
        self.encoder.run()?;
        Ok(self.encoder.output(0))
    }

    /// The trunk's hidden states `hidden[H · d]` for a normalised `x`, flow time `t`, step `dt`
    /// and condition tokens `cond[T · D_c]`: one step composed by hand, so the condition's part
    /// runs at every call ([`PolicyRunner::sample_with`] runs it once per chunk).
    pub fn trunk(
        &mut self,
        x: &ChunkMatrix,
        t: f32,
        dt: f32,
        cond: &[f32],
    ) -> anyhow::Result<&[f32]> {
        self.trunk.set_cond(cond)?;
        self.trunk_with_bound_cond(x, t, dt)?;
        Ok(self.trunk.step().output(0))
    }

    fn trunk_with_bound_cond(&mut self, x: &ChunkMatrix, t: f32, dt: f32) -> anyhow::Result<()> {
        self.trunk.set_time(t, dt)?;
        let step = self.trunk.step();
        for (dst, row) in step.input_mut(0).chunks_exact_mut(ACTION_DIM).zip(x.iter()) {
            dst.copy_from_slice(row);
        }
        step.run()
    }

    /// The base head's velocity `v[H · A]` for hidden states `hidden[H · d]`.
    pub fn head(&mut self, hidden: &[f32]) -> anyhow::Result<&[f32]> {
        self.head.input_mut(0).copy_from_slice(hidden);
        self.head.run()?;
        Ok(self.head.output(0))
    }

    /// The adapter's merged head's velocity, `None` without an adapter.
    pub fn adapter_head(&mut self, hidden: &[f32]) -> anyhow::Result<Option<&[f32]>> {
        let Some(a) = self.adapter.as_mut() else {
            return Ok(None);
        };
        a.head.input_mut(0).copy_from_slice(hidden);
        a.head.run()?;
        Ok(Some(a.head.output(0)))
    }

    /// The gate's α for condition tokens `cond[T · D_c]`, `None` without an adapter.
    pub fn gate(&mut self, cond: &[f32]) -> anyhow::Result<Option<f32>> {
        let Some(a) = self.adapter.as_mut() else {
            return Ok(None);
        };
        a.gate.input_mut(0).copy_from_slice(cond);
        a.gate.run()?;
        Ok(Some(a.gate.output(0)[0]))
    }

    /// The full chunk with the gate deciding ([`GateMode::Auto`]).
    pub fn sample(
        &mut self,
        obs: &Observation,
        x0: &ChunkMatrix,
        out: &mut Sample,
    ) -> anyhow::Result<()> {
        self.sample_with(obs, x0, GateMode::Auto, out)
    }

    /// The full chunk: encoder once, gate once, N Euler steps of trunk + (merged or base) head,
    /// denormalised. Allocates nothing itself.
    pub fn sample_with(
        &mut self,
        obs: &Observation,
        x0: &ChunkMatrix,
        mode: GateMode,
        out: &mut Sample,
    ) -> anyhow::Result<()> {
        self.sample_guided(obs, x0, mode, None, out)
    }

    /// [`PolicyRunner::sample_with`] with the chunk's rows pinned towards `guide` after every
    /// Euler step ([`crate::seam_guide`]); `None` samples freely.
    pub fn sample_guided(
        &mut self,
        obs: &Observation,
        x0: &ChunkMatrix,
        mode: GateMode,
        guide: Option<&SeamGuide>,
        out: &mut Sample,
    ) -> anyhow::Result<()> {
        ensure!(
            x0.iter().flatten().all(|v| v.is_finite()),
            "x0 is not finite"
        );
        let guide = guide.filter(|g| g.is_active());
        if let Some(g) = guide {
            g.check().map_err(anyhow::Error::msg)?;
        }
        self.encode(obs)?;
        self.trunk.set_cond(self.encoder.output(0))?;
        let (mut alpha, mut open) = (0.0f32, false);
        if let Some(a) = self.adapter.as_mut() {
            a.gate.input_mut(0).copy_from_slice(self.encoder.output(0));
            a.gate.run()?;
            alpha = a.gate.output(0)[0];
            ensure!(alpha.is_finite(), "gate α is not finite");
            open = match mode {
                GateMode::Auto => alpha >= a.threshold,
                GateMode::ForceOpen => true,
                GateMode::ForceClosed => false,
            };
        }
        let n = self.ode_steps;
        let dt = 1.0 / n as f32;
        out.x_final = *x0;
        out.max_abs_velocity = 0.0;
        for step in 0..n {
            let t = step as f32 * dt;
            self.trunk_with_bound_cond(&out.x_final, t, dt)?;
            let hidden = self.trunk.step().output(0);
            let head = match (open, self.adapter.as_mut()) {
                (true, Some(a)) => &mut a.head,
                _ => &mut self.head,
            };
            head.input_mut(0).copy_from_slice(hidden);
            head.run()?;
            let v = head.output(0);
            for (row, vr) in out.x_final.iter_mut().zip(v.chunks_exact(ACTION_DIM)) {
                for (x, &vi) in row.iter_mut().zip(vr.iter()) {
                    *x += dt * vi;
                    out.max_abs_velocity = out.max_abs_velocity.max(vi.abs());
                }
            }
            if let Some(g) = guide {
                pin_chunk(&mut out.x_final, x0, g, (step + 1) as f32 * dt);
            }
        }
        ensure!(
            out.x_final.iter().flatten().all(|v| v.is_finite()),
            "policy output is not finite"
        );
        for (a, x) in out.actions.iter_mut().zip(out.x_final.iter()) {
            *a = self.action_norm.denormalize(x);
        }
        out.alpha = alpha;
        out.gate_open = open;
        out.adapter_id = self.adapter.as_ref().map_or(0, |a| a.id);
        out.adapter_version = self.adapter.as_ref().map_or(0, |a| a.version);
        Ok(())
    }
}
