//! The two small graphs every package shares the definition of, with a plain Rust reference
//! forward pass each: the MLP head (where LoRA attaches) and the gate.
//!
//! Head: `RMSNorm(d) → Linear(d, d) → GELU(tanh) → Linear(d, A)`, applied to every token:
//! `r = x / sqrt(mean(x²) + ε) ⊙ g`, `h = gelu(W1 r + b1)`, `v = W2 h + b2`.
//!
//! Gate: `Linear(D_c, 16)` → ReLU per token → mean over tokens → `Linear(16, 32)` → ReLU →
//! `Linear(32, 1)` → sigmoid, giving α ∈ (0, 1) per batch row.
//!
//! Weights are PyTorch-layout: `w[out][in]`, row-major.

use crate::onnx_graph::{Attr, Dim, GraphBuilder};
use onnx_protobuf::ModelProto;

/// RMSNorm epsilon of the head.
pub const RMS_EPS: f32 = 1e-6;
/// Gate widths: per-token projection and hidden layer.
pub const GATE_TOKEN_DIM: usize = 16;
/// Hidden width of the gate's MLP after pooling.
pub const GATE_HIDDEN_DIM: usize = 32;

/// `GELU` with the tanh approximation.
pub fn gelu_tanh(x: f32) -> f32 {
    const C: f32 = 0.797_884_6; // sqrt(2/π)
    0.5 * x * (1.0 + (C * (x + 0.044715 * x * x * x)).tanh())
}

/// Weights of the head.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadWeights {
    /// Input width d.
    pub d: usize,
    /// Output width A.
    pub out: usize,
    /// RMSNorm gain g[d].
    pub rms_weight: Vec<f32>,
    /// First Linear, d × d.
    pub w1: Vec<f32>,
    /// First bias, d.
    pub b1: Vec<f32>,
    /// Second Linear, A × d.
    pub w2: Vec<f32>,
    /// Second bias, A.
    pub b2: Vec<f32>,
}

impl HeadWeights {
    /// Checks the vector lengths against `d` and `out`.
    pub fn check(&self) -> Result<(), String> {
        let (d, a) = (self.d, self.out);
        let lens = [
            ("rms_weight", self.rms_weight.len(), d),
            ("w1", self.w1.len(), d * d),
            ("b1", self.b1.len(), d),
            ("w2", self.w2.len(), a * d),
            ("b2", self.b2.len(), a),
        ];
        for (name, got, want) in lens {
            if got != want {
                return Err(format!("head {name}: {got} values, need {want}"));
            }
        }
        Ok(())
    }

    /// Whether every weight is finite.
    pub fn is_finite(&self) -> bool {
        [&self.rms_weight, &self.w1, &self.b1, &self.w2, &self.b2]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }

    /// Reference forward pass for one token `x[d]` → `v[A]`.
    pub fn forward_token(&self, x: &[f32]) -> Vec<f32> {
        let d = self.d;
        let ms = x.iter().map(|v| v * v).sum::<f32>() / d as f32;
        let inv = 1.0 / (ms + RMS_EPS).sqrt();
        let r: Vec<f32> = (0..d).map(|i| x[i] * inv * self.rms_weight[i]).collect();
        let h: Vec<f32> = (0..d)
            .map(|o| gelu_tanh(self.b1[o] + (0..d).map(|i| self.w1[o * d + i] * r[i]).sum::<f32>()))
            .collect();
        (0..self.out)
            .map(|o| self.b2[o] + (0..d).map(|i| self.w2[o * d + i] * h[i]).sum::<f32>())
            .collect()
    }
}

/// The head as an ONNX graph: `hidden f32[B,H,d]` → `velocity f32[B,H,A]`.
pub fn head_graph(w: &HeadWeights, horizon: usize) -> ModelProto {
    let mut g = GraphBuilder::new("head");
    let dims = [
        Dim::Named("B"),
        Dim::Fixed(horizon as i64),
        Dim::Fixed(w.d as i64),
    ];
    let x = g.input("hidden", &dims);
    let sq = g.op("Mul", &[&x, &x], &[]);
    let ms = g.op(
        "ReduceMean",
        &[&sq],
        &[Attr::Ints("axes", vec![-1]), Attr::Int("keepdims", 1)],
    );
    let eps = g.scalar("rms_eps", RMS_EPS);
    let mse = g.op("Add", &[&ms, &eps], &[]);
    let rms = g.op("Sqrt", &[&mse], &[]);
    let xn = g.op("Div", &[&x, &rms], &[]);
    let gain = g.weight("rms_weight", &[w.d as i64], &w.rms_weight);
    let r = g.op("Mul", &[&xn, &gain], &[]);
    let h1 = g.linear("linear1", &r, &w.w1, Some(&w.b1), w.d, w.d);
    let h = gelu_tanh_node(&mut g, &h1);
    let v = g.linear("linear2", &h, &w.w2, Some(&w.b2), w.d, w.out);
    g.output(
        "velocity",
        &v,
        &[
            Dim::Named("B"),
            Dim::Fixed(horizon as i64),
            Dim::Fixed(w.out as i64),
        ],
    );
    g.finish()
}

/// Adds `0.5·x·(1 + tanh(√(2/π)·(x + 0.044715·x³)))` (GELU needs opset 20; this is opset 17).
pub fn gelu_tanh_node(g: &mut GraphBuilder, x: &str) -> String {
    let x2 = g.op("Mul", &[x, x], &[]);
    let x3 = g.op("Mul", &[&x2, x], &[]);
    let k = g.scalar("gelu_k", 0.044715);
    let kx3 = g.op("Mul", &[&x3, &k], &[]);
    let inner = g.op("Add", &[x, &kx3], &[]);
    let c = g.scalar("gelu_c", 0.797_884_6);
    let scaled = g.op("Mul", &[&inner, &c], &[]);
    let t = g.op("Tanh", &[&scaled], &[]);
    let one = g.scalar("one", 1.0);
    let onep = g.op("Add", &[&t, &one], &[]);
    let half = g.scalar("half", 0.5);
    let hx = g.op("Mul", &[x, &half], &[]);
    g.op("Mul", &[&hx, &onep], &[])
}

/// Weights of the gate.
#[derive(Clone, Debug, PartialEq)]
pub struct GateWeights {
    /// Condition token size D_c.
    pub d_cond: usize,
    /// Per-token Linear, 16 × D_c.
    pub w1: Vec<f32>,
    /// Its bias, 16.
    pub b1: Vec<f32>,
    /// Hidden Linear, 32 × 16.
    pub w2: Vec<f32>,
    /// Its bias, 32.
    pub b2: Vec<f32>,
    /// Output Linear, 1 × 32.
    pub w3: Vec<f32>,
    /// Its bias, 1.
    pub b3: Vec<f32>,
}

impl GateWeights {
    /// Checks the vector lengths.
    pub fn check(&self) -> Result<(), String> {
        let (t, h, c) = (GATE_TOKEN_DIM, GATE_HIDDEN_DIM, self.d_cond);
        let lens = [
            ("w1", self.w1.len(), t * c),
            ("b1", self.b1.len(), t),
            ("w2", self.w2.len(), h * t),
            ("b2", self.b2.len(), h),
            ("w3", self.w3.len(), h),
            ("b3", self.b3.len(), 1),
        ];
        for (name, got, want) in lens {
            if got != want {
                return Err(format!("gate {name}: {got} values, need {want}"));
            }
        }
        Ok(())
    }

    /// Whether every weight is finite.
    pub fn is_finite(&self) -> bool {
        [&self.w1, &self.b1, &self.w2, &self.b2, &self.w3, &self.b3]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }

    /// Reference forward pass for one observation's condition tokens `cond[T][D_c]` (row-major).
    pub fn forward(&self, cond: &[f32]) -> f32 {
        let (c, td) = (self.d_cond, GATE_TOKEN_DIM);
        let tokens = cond.len() / c;
        let mut pooled = vec![0.0f32; td];
        for t in 0..tokens {
            let x = &cond[t * c..(t + 1) * c];
            for (o, p) in pooled.iter_mut().enumerate() {
                let v = self.b1[o] + (0..c).map(|i| self.w1[o * c + i] * x[i]).sum::<f32>();
                *p += v.max(0.0);
            }
        }
        pooled.iter_mut().for_each(|p| *p /= tokens.max(1) as f32);
        let hidden: Vec<f32> = (0..GATE_HIDDEN_DIM)
            .map(|o| {
                (self.b2[o]
                    + (0..td)
                        .map(|i| self.w2[o * td + i] * pooled[i])
                        .sum::<f32>())
                .max(0.0)
            })
            .collect();
        let z = self.b3[0]
            + (0..GATE_HIDDEN_DIM)
                .map(|i| self.w3[i] * hidden[i])
                .sum::<f32>();
        1.0 / (1.0 + (-z).exp())
    }
}

/// The gate as an ONNX graph: `cond f32[B,T,D_c]` → `alpha f32[B,1]`.
pub fn gate_graph(w: &GateWeights, cond_tokens: usize) -> ModelProto {
    let mut g = GraphBuilder::new("gate");
    let c = g.input(
        "cond",
        &[
            Dim::Named("B"),
            Dim::Fixed(cond_tokens as i64),
            Dim::Fixed(w.d_cond as i64),
        ],
    );
    let t = g.linear(
        "gate.token",
        &c,
        &w.w1,
        Some(&w.b1),
        w.d_cond,
        GATE_TOKEN_DIM,
    );
    let tr = g.op("Relu", &[&t], &[]);
    let pooled = g.op(
        "ReduceMean",
        &[&tr],
        &[Attr::Ints("axes", vec![1]), Attr::Int("keepdims", 0)],
    );
    let h = g.linear(
        "gate.hidden",
        &pooled,
        &w.w2,
        Some(&w.b2),
        GATE_TOKEN_DIM,
        GATE_HIDDEN_DIM,
    );
    let hr = g.op("Relu", &[&h], &[]);
    let z = g.linear("gate.out", &hr, &w.w3, Some(&w.b3), GATE_HIDDEN_DIM, 1);
    let a = g.op("Sigmoid", &[&z], &[]);
    g.output("alpha", &a, &[Dim::Named("B"), Dim::Fixed(1)]);
    g.finish()
}
