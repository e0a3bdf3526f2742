//! Policy and adapter packages from random weights, with the same ONNX contract as a trained
//! export (design brief §6), for tests and benchmarks until (and besides) a trained policy.
//!
//! The encoder and trunk are small but real graphs with the contract's inputs and outputs:
//! - encoder: `cond = tanh(reshape(W_p · point + W_q · proprio_frame))`, one token per point;
//! - trunk: `h = W_x · x + pos + w_t · t + w_dt · dt + W_c · mean(cond)`, then blocks of
//!   single-head cross-attention to `cond` and a GELU MLP (both residual), `hidden = tanh(h)`;
//!   with the design's 3 blocks its cost is close to the DiTX trunk's.
//!
//! The head is [`head_graph`] and the gate [`gate_graph`]; an adapter's head merges random LoRA
//! factors `W + s·B·A` into the base head's weights.

use crate::graphs::{
    GATE_HIDDEN_DIM, GATE_TOKEN_DIM, GateWeights, HeadWeights, gate_graph, head_graph,
};
use crate::onnx_graph::{Attr, Dim, GraphBuilder, to_bytes};
use crate::package::{
    ADAPTER_FORMAT, ADAPTER_MANIFEST, AdapterFiles, AdapterManifest, LoraSettings,
    NormalizationStats, POLICY_FORMAT, POLICY_MANIFEST, PackageError, PolicyDims, PolicyFiles,
    PolicyManifest, write_package,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shm_types::dims::{ACTION_DIM, DEFAULT_ODE_STEPS, H_PRED, K_OBS, PROPRIO_DIM};
use std::path::Path;

/// Sizes of a fixture policy.
#[derive(Clone, Copy, Debug)]
pub struct FixtureSize {
    /// Points per frame M.
    pub points_per_frame: usize,
    /// Condition token size D_c.
    pub cond_dim: usize,
    /// Trunk width d.
    pub hidden_dim: usize,
    /// Cross-attention + MLP blocks in the trunk (the design's DiTX has 3).
    pub trunk_blocks: usize,
}

impl Default for FixtureSize {
    /// The design brief's starting size: M = 64, D_c = 64, d = 96, a 3-block trunk.
    fn default() -> Self {
        Self {
            points_per_frame: 64,
            cond_dim: 64,
            hidden_dim: 96,
            trunk_blocks: 3,
        }
    }
}

/// A fixture policy written to disk.
#[derive(Clone, Debug)]
pub struct PolicyFixture {
    /// sha256 of its `policy.toml`.
    pub sha256: String,
    /// Its dimensions.
    pub dims: PolicyDims,
    /// The base head's weights (an adapter merges LoRA into them).
    pub head: HeadWeights,
}

fn randn(rng: &mut StdRng, n: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|_| rng.random_range(-1.0f32..1.0) * scale)
        .collect()
}

/// Normalisation statistics of the fixture: a 0.4 × 0.6 × 0.5 m workspace, 6D rotation and
/// gripper in [−1, 1] / [0, 1].
pub fn fixture_stats() -> NormalizationStats {
    let pose_min = vec![0.3, -0.3, 0.0, -1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 0.0];
    let pose_max = vec![0.7, 0.3, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
    NormalizationStats {
        action_min: pose_min.clone(),
        action_max: pose_max.clone(),
        proprio_min: pose_min,
        proprio_max: pose_max,
        point_min: vec![0.2, -0.4, -0.05],
        point_max: vec![0.8, 0.4, 0.5],
    }
}

/// Encoder graph: `points f32[B,K,M,3]`, `proprio f32[B,K,10]` → `cond f32[B,K·M,D_c]`.
pub fn encoder_graph(rng: &mut StdRng, m: usize, dc: usize) -> Vec<u8> {
    let mut g = GraphBuilder::new("encoder");
    let (k, t) = (K_OBS as i64, (K_OBS * m) as i64);
    let pts = g.input(
        "points",
        &[
            Dim::Named("B"),
            Dim::Fixed(k),
            Dim::Fixed(m as i64),
            Dim::Fixed(3),
        ],
    );
    let pro = g.input(
        "proprio",
        &[
            Dim::Named("B"),
            Dim::Fixed(k),
            Dim::Fixed(PROPRIO_DIM as i64),
        ],
    );
    let wp = randn(rng, dc * 3, 0.8);
    let bp = randn(rng, dc, 0.1);
    let p = g.linear("enc.point", &pts, &wp, Some(&bp), 3, dc);
    let wq = randn(rng, dc * PROPRIO_DIM, 0.4);
    let q = g.linear("enc.proprio", &pro, &wq, None, PROPRIO_DIM, dc);
    let axes = g.ints("axis2", &[2]);
    let q4 = g.op("Unsqueeze", &[&q, &axes], &[]);
    let sum = g.op("Add", &[&p, &q4], &[]);
    let shape = g.ints("tokens_shape", &[0, t, dc as i64]);
    let flat = g.op("Reshape", &[&sum, &shape], &[]);
    let c = g.op("Tanh", &[&flat], &[]);
    g.output(
        "cond",
        &c,
        &[Dim::Named("B"), Dim::Fixed(t), Dim::Fixed(dc as i64)],
    );
    to_bytes(&g.finish())
}

/// Trunk graph: `x f32[B,H,10]`, `t f32[B]`, `dt f32[B]`, `cond f32[B,T,D_c]` → `hidden f32[B,H,d]`.
pub fn trunk_graph(rng: &mut StdRng, tokens: usize, dc: usize, d: usize, blocks: usize) -> Vec<u8> {
    let mut g = GraphBuilder::new("trunk");
    let h = H_PRED as i64;
    let x = g.input(
        "x",
        &[
            Dim::Named("B"),
            Dim::Fixed(h),
            Dim::Fixed(ACTION_DIM as i64),
        ],
    );
    let t = g.input("t", &[Dim::Named("B")]);
    let dt = g.input("dt", &[Dim::Named("B")]);
    let cond = g.input(
        "cond",
        &[
            Dim::Named("B"),
            Dim::Fixed(tokens as i64),
            Dim::Fixed(dc as i64),
        ],
    );
    let wx = randn(rng, d * ACTION_DIM, 0.5);
    let ex = g.linear("trunk.x", &x, &wx, None, ACTION_DIM, d);
    let pos = g.weight("trunk.pos", &[h, d as i64], &randn(rng, H_PRED * d, 0.2));
    let axes = g.ints("axes12", &[1, 2]);
    let t3 = g.op("Unsqueeze", &[&t, &axes], &[]);
    let wt = g.weight("trunk.t", &[d as i64], &randn(rng, d, 0.5));
    let et = g.op("Mul", &[&t3, &wt], &[]);
    let dt3 = g.op("Unsqueeze", &[&dt, &axes], &[]);
    let wdt = g.weight("trunk.dt", &[d as i64], &randn(rng, d, 0.5));
    let edt = g.op("Mul", &[&dt3, &wdt], &[]);
    let pooled = g.op(
        "ReduceMean",
        &[&cond],
        &[Attr::Ints("axes", vec![1]), Attr::Int("keepdims", 1)],
    );
    let wc = randn(rng, d * dc, 0.5);
    let bc = randn(rng, d, 0.1);
    let ec = g.linear("trunk.cond", &pooled, &wc, Some(&bc), dc, d);
    let s1 = g.op("Add", &[&ex, &pos], &[]);
    let s2 = g.op("Add", &[&s1, &et], &[]);
    let s3 = g.op("Add", &[&s2, &edt], &[]);
    let mut hcur = g.op("Add", &[&s3, &ec], &[]);
    for b in 0..blocks {
        hcur = cross_attention_block(&mut g, rng, &hcur, &cond, dc, d, b);
    }
    let hid = g.op("Tanh", &[&hcur], &[]);
    g.output(
        "hidden",
        &hid,
        &[Dim::Named("B"), Dim::Fixed(h), Dim::Fixed(d as i64)],
    );
    to_bytes(&g.finish())
}

/// `h + W_o·softmax(q kᵀ/√d)·v` with `q = W_q h`, `k = W_k c`, `v = W_v c`, then
/// `h + W_2·gelu(W_1 h)` (width 2d).
fn cross_attention_block(
    g: &mut GraphBuilder,
    rng: &mut StdRng,
    h: &str,
    cond: &str,
    dc: usize,
    d: usize,
    b: usize,
) -> String {
    let sd = 0.5 / (d as f32).sqrt();
    let sc = 0.5 / (dc as f32).sqrt();
    let q = g.linear(
        &format!("trunk.{b}.q"),
        h,
        &randn(rng, d * d, sd),
        None,
        d,
        d,
    );
    let k = g.linear(
        &format!("trunk.{b}.k"),
        cond,
        &randn(rng, d * dc, sc),
        None,
        dc,
        d,
    );
    let v = g.linear(
        &format!("trunk.{b}.v"),
        cond,
        &randn(rng, d * dc, sc),
        None,
        dc,
        d,
    );
    let kt = g.op("Transpose", &[&k], &[Attr::Ints("perm", vec![0, 2, 1])]);
    let scores = g.op("MatMul", &[&q, &kt], &[]);
    let scale = g.scalar("attn_scale", 1.0 / (d as f32).sqrt());
    let scaled = g.op("Mul", &[&scores, &scale], &[]);
    let attn = g.op("Softmax", &[&scaled], &[Attr::Int("axis", -1)]);
    let mixed = g.op("MatMul", &[&attn, &v], &[]);
    let o = g.linear(
        &format!("trunk.{b}.o"),
        &mixed,
        &randn(rng, d * d, sd),
        None,
        d,
        d,
    );
    let h1 = g.op("Add", &[h, &o], &[]);
    let m1 = g.linear(
        &format!("trunk.{b}.mlp1"),
        &h1,
        &randn(rng, 2 * d * d, sd),
        Some(&randn(rng, 2 * d, 0.05)),
        d,
        2 * d,
    );
    let act = crate::graphs::gelu_tanh_node(g, &m1);
    let m2 = g.linear(
        &format!("trunk.{b}.mlp2"),
        &act,
        &randn(rng, 2 * d * d, sd / 1.4),
        None,
        2 * d,
        d,
    );
    g.op("Add", &[&h1, &m2], &[])
}

/// Random head weights for width `d`.
pub fn random_head(rng: &mut StdRng, d: usize) -> HeadWeights {
    let s = 1.0 / (d as f32).sqrt();
    HeadWeights {
        d,
        out: ACTION_DIM,
        rms_weight: (0..d)
            .map(|_| 1.0 + rng.random_range(-0.1f32..0.1))
            .collect(),
        w1: randn(rng, d * d, 1.5 * s),
        b1: randn(rng, d, 0.1),
        w2: randn(rng, ACTION_DIM * d, 1.5 * s),
        b2: randn(rng, ACTION_DIM, 0.1),
    }
}

/// The `policy.toml` text of a manifest.
pub fn manifest_text<T: serde::Serialize>(m: &T) -> String {
    toml::to_string(m).expect("manifests serialise to TOML")
}

/// Writes a fixture policy package into `dir` from `seed`.
pub fn write_policy(
    dir: &Path,
    seed: u64,
    size: FixtureSize,
) -> Result<PolicyFixture, PackageError> {
    let mut rng = StdRng::seed_from_u64(seed);
    let dims = PolicyDims {
        obs_frames: K_OBS,
        points_per_frame: size.points_per_frame,
        horizon: H_PRED,
        action_dim: ACTION_DIM,
        proprio_dim: PROPRIO_DIM,
        cond_tokens: K_OBS * size.points_per_frame,
        cond_dim: size.cond_dim,
        hidden_dim: size.hidden_dim,
    };
    let encoder = encoder_graph(&mut rng, dims.points_per_frame, dims.cond_dim);
    let trunk = trunk_graph(
        &mut rng,
        dims.cond_tokens,
        dims.cond_dim,
        dims.hidden_dim,
        size.trunk_blocks,
    );
    let head_w = random_head(&mut rng, dims.hidden_dim);
    let head = to_bytes(&head_graph(&head_w, H_PRED));
    let files: [(&str, &[u8]); 3] = [
        ("encoder.onnx", &encoder),
        ("trunk.onnx", &trunk),
        ("head.onnx", &head),
    ];
    let sha256 = write_package(dir, POLICY_MANIFEST, &files, |entry| {
        let mut training = toml::Table::new();
        training.insert(
            "source".into(),
            toml::Value::String(format!("random fixture, seed {seed}")),
        );
        manifest_text(&PolicyManifest {
            format: POLICY_FORMAT.into(),
            name: "fixture".into(),
            dims,
            ode_steps: DEFAULT_ODE_STEPS,
            normalization: fixture_stats(),
            files: PolicyFiles {
                encoder: entry("encoder.onnx"),
                trunk: entry("trunk.onnx"),
                head: entry("head.onnx"),
            },
            training,
        })
    })?;
    Ok(PolicyFixture {
        sha256,
        dims,
        head: head_w,
    })
}

/// The parts of an adapter package before it is written; tests corrupt them on purpose.
#[derive(Clone, Debug)]
pub struct AdapterParts {
    /// Version.
    pub version: u32,
    /// sha256 of the base policy's manifest.
    pub base_policy_sha256: String,
    /// LoRA rank and scale.
    pub lora: LoraSettings,
    /// Gate threshold.
    pub gate_threshold: f32,
    /// Merged head weights.
    pub head: HeadWeights,
    /// Gate weights.
    pub gate: GateWeights,
    /// `head.onnx` bytes (from `head`, unless replaced).
    pub head_onnx: Vec<u8>,
    /// `gate.onnx` bytes (from `gate`, unless replaced).
    pub gate_onnx: Vec<u8>,
    /// `lora.safetensors` bytes.
    pub lora_safetensors: Vec<u8>,
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// `lora.safetensors` bytes from named f32 tensors with shapes.
pub fn safetensors_bytes(tensors: &[(&str, Vec<usize>, &[f32])]) -> Vec<u8> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, d)| ((*n).to_owned(), s.clone(), f32_bytes(d)))
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .expect("shape fits data"),
            )
        })
        .collect();
    safetensors::serialize(views, None).expect("safetensors serialisation of valid views")
}

/// Random adapter parts for a fixture policy. `gate_bias` sets the gate's output bias: large
/// positive keeps it open (α ≈ 1), large negative closed (α ≈ 0), 0 lets the observation decide.
pub fn adapter_parts(
    policy: &PolicyFixture,
    seed: u64,
    version: u32,
    gate_bias: f32,
) -> AdapterParts {
    let mut rng = StdRng::seed_from_u64(seed);
    let (d, a, r, s) = (policy.dims.hidden_dim, ACTION_DIM, 4usize, 0.5f32);
    let a1 = randn(&mut rng, r * d, 0.5 / (d as f32).sqrt());
    let b1 = randn(&mut rng, d * r, 0.5);
    let a2 = randn(&mut rng, r * d, 0.5 / (d as f32).sqrt());
    let b2 = randn(&mut rng, a * r, 0.5);
    let mut head = policy.head.clone();
    merge_lora(&mut head.w1, &b1, &a1, d, d, r, s);
    merge_lora(&mut head.w2, &b2, &a2, a, d, r, s);
    let dc = policy.dims.cond_dim;
    let gate = GateWeights {
        d_cond: dc,
        w1: randn(&mut rng, GATE_TOKEN_DIM * dc, 1.0 / (dc as f32).sqrt()),
        b1: randn(&mut rng, GATE_TOKEN_DIM, 0.1),
        w2: randn(&mut rng, GATE_HIDDEN_DIM * GATE_TOKEN_DIM, 0.25),
        b2: randn(&mut rng, GATE_HIDDEN_DIM, 0.1),
        w3: randn(&mut rng, GATE_HIDDEN_DIM, 0.2),
        b3: vec![gate_bias],
    };
    let lora_safetensors = safetensors_bytes(&[
        ("head.linear1.lora_a", vec![r, d], &a1),
        ("head.linear1.lora_b", vec![d, r], &b1),
        ("head.linear2.lora_a", vec![r, d], &a2),
        ("head.linear2.lora_b", vec![a, r], &b2),
        ("gate.token.weight", vec![GATE_TOKEN_DIM, dc], &gate.w1),
        ("gate.token.bias", vec![GATE_TOKEN_DIM], &gate.b1),
        (
            "gate.hidden.weight",
            vec![GATE_HIDDEN_DIM, GATE_TOKEN_DIM],
            &gate.w2,
        ),
        ("gate.hidden.bias", vec![GATE_HIDDEN_DIM], &gate.b2),
        ("gate.out.weight", vec![1, GATE_HIDDEN_DIM], &gate.w3),
        ("gate.out.bias", vec![1], &gate.b3),
    ]);
    AdapterParts {
        version,
        base_policy_sha256: policy.sha256.clone(),
        lora: LoraSettings { rank: r, scale: s },
        gate_threshold: 0.5,
        head_onnx: to_bytes(&head_graph(&head, H_PRED)),
        gate_onnx: to_bytes(&gate_graph(&gate, policy.dims.cond_tokens)),
        head,
        gate,
        lora_safetensors,
    }
}

/// `w[out][in] += s · B[out][r] · A[r][in]`.
pub fn merge_lora(w: &mut [f32], b: &[f32], a: &[f32], out: usize, inp: usize, r: usize, s: f32) {
    for o in 0..out {
        for i in 0..inp {
            w[o * inp + i] += s * (0..r).map(|k| b[o * r + k] * a[k * inp + i]).sum::<f32>();
        }
    }
}

impl AdapterParts {
    /// Rebuilds the ONNX bytes from the (possibly edited) weights.
    pub fn rebuild_graphs(&mut self, cond_tokens: usize) {
        self.head_onnx = to_bytes(&head_graph(&self.head, H_PRED));
        self.gate_onnx = to_bytes(&gate_graph(&self.gate, cond_tokens));
    }

    /// Writes the package atomically into `dir`; returns the manifest's sha256.
    pub fn write(&self, dir: &Path) -> Result<String, PackageError> {
        let files: [(&str, &[u8]); 3] = [
            ("head.onnx", &self.head_onnx),
            ("gate.onnx", &self.gate_onnx),
            ("lora.safetensors", &self.lora_safetensors),
        ];
        write_package(dir, ADAPTER_MANIFEST, &files, |entry| {
            manifest_text(&AdapterManifest {
                format: ADAPTER_FORMAT.into(),
                version: self.version,
                base_policy_sha256: self.base_policy_sha256.clone(),
                lora: self.lora.clone(),
                gate_threshold: self.gate_threshold,
                files: AdapterFiles {
                    head: entry("head.onnx"),
                    gate: entry("gate.onnx"),
                    lora: entry("lora.safetensors"),
                },
                training: toml::Table::new(),
            })
        })
    }
}
