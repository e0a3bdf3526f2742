//! A known-answer case for FlowCorrect, without a trained policy: a random head, a synthetic
//! trunk exported as ONNX (so hidden states come from ONNX Runtime, as with a real policy) and
//! samples in two regions of condition space. Corrections in region A ask for the base end
//! point shifted by a fixed δ; anchors in region B ask for the base end point itself.
//!
//! Synthetic trunk: `hidden = tanh(x Wxᵀ + P[h] + mean_T(cond) Wcᵀ + t·w_t)`, with x and t
//! entering weakly (see [`SyntheticSpec::x_gain`]).

use super::flow_edit::{BatchGuide, EditSample, integrate};
use super::lora::HeadMats;
use super::trunk::{OrtTrunk, Trunk};
use policy::graphs::HeadWeights;
use policy::onnx_graph::{Attr, Dim, GraphBuilder, to_bytes};
use policy::package::PolicyDims;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Sizes of the synthetic case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticSpec {
    /// Hidden width d.
    pub hidden_dim: usize,
    /// Condition tokens T.
    pub cond_tokens: usize,
    /// Condition token size D_c.
    pub cond_dim: usize,
    /// Horizon H.
    pub horizon: usize,
    /// Action size A.
    pub action_dim: usize,
    /// Euler steps N.
    pub ode_steps: usize,
    /// Gain of the latent x and of the flow time in the hidden state. Small gains give a
    /// nearly straight base flow, as a consistency-trained policy has; on a strongly curved
    /// field the straight-line targets v*_n cannot all be met, and the loss has a floor.
    pub x_gain: f32,
    /// Seed of the random head, trunk and samples.
    pub seed: u64,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            hidden_dim: 32,
            cond_tokens: 8,
            cond_dim: 12,
            horizon: shm_types::dims::H_PRED,
            action_dim: shm_types::dims::ACTION_DIM,
            ode_steps: shm_types::dims::DEFAULT_ODE_STEPS,
            x_gain: 0.05,
            seed: 3,
        }
    }
}

impl SyntheticSpec {
    /// Policy dimensions of the case (for [`OrtTrunk::new`]).
    pub fn dims(&self) -> PolicyDims {
        PolicyDims {
            obs_frames: shm_types::dims::K_OBS,
            points_per_frame: self.cond_tokens / shm_types::dims::K_OBS,
            horizon: self.horizon,
            action_dim: self.action_dim,
            proprio_dim: shm_types::dims::PROPRIO_DIM,
            cond_tokens: self.cond_tokens,
            cond_dim: self.cond_dim,
            hidden_dim: self.hidden_dim,
        }
    }
}

fn uniform(rng: &mut StdRng, n: usize, s: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-s..s)).collect()
}

/// A random head of the spec's sizes.
pub fn random_head(spec: &SyntheticSpec, rng: &mut StdRng) -> HeadWeights {
    let (d, a) = (spec.hidden_dim, spec.action_dim);
    let k = 1.0 / (d as f32).sqrt();
    HeadWeights {
        d,
        out: a,
        rms_weight: (0..d).map(|_| rng.random_range(0.8..1.2)).collect(),
        w1: uniform(rng, d * d, 1.7 * k),
        b1: uniform(rng, d, 0.1),
        w2: uniform(rng, a * d, 1.7 * k),
        b2: uniform(rng, a, 0.1),
    }
}

/// The synthetic trunk's ONNX bytes: `x f32[B,H,A], t f32[B], dt f32[B], cond f32[B,T,D_c] →
/// hidden f32[B,H,d]` (dt is an input of the contract; this trunk ignores it).
pub fn synthetic_trunk_onnx(spec: &SyntheticSpec, rng: &mut StdRng) -> Vec<u8> {
    let (d, a, h, t, c) = (
        spec.hidden_dim,
        spec.action_dim,
        spec.horizon,
        spec.cond_tokens,
        spec.cond_dim,
    );
    let mut g = GraphBuilder::new("synthetic_trunk");
    let b = Dim::Named("B");
    let x = g.input("x", &[b, Dim::Fixed(h as i64), Dim::Fixed(a as i64)]);
    let time = g.input("t", &[b]);
    let _dt = g.input("dt", &[b]);
    let cond = g.input("cond", &[b, Dim::Fixed(t as i64), Dim::Fixed(c as i64)]);
    let hx = g.linear("trunk.x", &x, &uniform(rng, d * a, spec.x_gain), None, a, d);
    let pos = g.weight(
        "trunk.pos",
        &[h as i64, d as i64],
        &uniform(rng, h * d, 0.5),
    );
    let cm = g.op(
        "ReduceMean",
        &[&cond],
        &[Attr::Ints("axes", vec![1]), Attr::Int("keepdims", 1)],
    );
    let hc = g.linear("trunk.cond", &cm, &uniform(rng, d * c, 0.8), None, c, d);
    let axes = g.ints("t_axes", &[1, 2]);
    let t3 = g.op("Unsqueeze", &[&time, &axes], &[]);
    let wt = g.weight("trunk.t", &[d as i64], &uniform(rng, d, spec.x_gain));
    let ht = g.op("Mul", &[&t3, &wt], &[]);
    let s1 = g.op("Add", &[&hx, &pos], &[]);
    let s2 = g.op("Add", &[&s1, &hc], &[]);
    let s3 = g.op("Add", &[&s2, &ht], &[]);
    let hidden = g.op("Tanh", &[&s3], &[]);
    g.output(
        "hidden",
        &hidden,
        &[b, Dim::Fixed(h as i64), Dim::Fixed(d as i64)],
    );
    to_bytes(&g.finish())
}

/// The whole known-answer case.
pub struct SyntheticCase {
    /// The sizes and seed it was made from.
    pub spec: SyntheticSpec,
    /// The base head.
    pub head: HeadWeights,
    /// The synthetic trunk's ONNX bytes.
    pub trunk_onnx: Vec<u8>,
    /// Correction shift δ added to the base end point in region A.
    pub delta: Vec<f32>,
}

impl SyntheticCase {
    /// A case from a spec.
    pub fn new(spec: SyntheticSpec) -> anyhow::Result<Self> {
        let mut rng = StdRng::seed_from_u64(spec.seed);
        let head = random_head(&spec, &mut rng);
        let trunk_onnx = synthetic_trunk_onnx(&spec, &mut rng);
        let delta = (0..spec.action_dim)
            .map(|j| {
                if j < 3 {
                    0.3
                } else if j == 9 {
                    -0.2
                } else {
                    0.0
                }
            })
            .collect();
        Ok(Self {
            spec,
            head,
            trunk_onnx,
            delta,
        })
    }

    /// An ONNX Runtime session over the synthetic trunk, `max_rows` samples per call.
    pub fn trunk(&self, max_rows: usize) -> anyhow::Result<OrtTrunk> {
        OrtTrunk::new(&self.trunk_onnx, &self.spec.dims(), 1, max_rows)
    }

    /// Condition tokens of region A (`corrected`) or B: a region centre plus token noise.
    pub fn cond(&self, corrected: bool, rng: &mut StdRng) -> Vec<f32> {
        let (t, c) = (self.spec.cond_tokens, self.spec.cond_dim);
        let noise = Normal::new(0.0f32, 0.3).expect("positive std");
        let centre = if corrected { 1.0 } else { -1.0 };
        (0..t * c)
            .map(|k| centre * if k % c < c / 2 { 1.0 } else { -0.5 } + noise.sample(rng))
            .collect()
    }

    /// `corrections` samples in region A (target: base end point + δ, every row masked) and
    /// `anchors` in region B (target: base end point), each with its own x0 and condition.
    pub fn samples(
        &self,
        corrections: usize,
        anchors: usize,
        seed: u64,
    ) -> anyhow::Result<Vec<EditSample>> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut trunk = self.trunk(1)?;
        let head = HeadMats::from_weights(&self.head)?;
        let normal = Normal::new(0.0f32, 1.0).expect("positive std");
        let (h, a) = (self.spec.horizon, self.spec.action_dim);
        let mut out = Vec::with_capacity(corrections + anchors);
        for i in 0..corrections + anchors {
            let corrected = i < corrections;
            let cond = self.cond(corrected, &mut rng);
            let x0: Vec<f32> = (0..h * a).map(|_| normal.sample(&mut rng)).collect();
            let base_end = integrate(
                &mut trunk as &mut dyn Trunk,
                &head,
                None,
                &x0,
                &cond,
                1,
                self.spec.ode_steps,
                &BatchGuide::none(),
            )?;
            let target = if corrected {
                base_end
                    .iter()
                    .enumerate()
                    .map(|(k, v)| v + self.delta[k % a])
                    .collect()
            } else {
                base_end
            };
            out.push(EditSample {
                cond,
                x0,
                target,
                mask: vec![corrected; h],
                anchor: !corrected,
                guide: Vec::new(),
                guide_weights: Vec::new(),
            });
        }
        Ok(out)
    }
}
