//! Stage 2, the gate (paper §IV-D): with the adapter frozen, `α = g_ψ(c)` learns to open where
//! corrections were, with `BCE(α, y) + λ·α(1 − α)` (the ambiguity penalty pushes α to 0 or 1).
//!
//! The gate is the shared definition of `policy::graphs::GateWeights`: `Linear(D_c, 16)` →
//! ReLU per token, mean over tokens, `Linear(16, 32)` → ReLU, `Linear(32, 1)` → sigmoid.

use super::adam::{Adam, AdamConfig};
use super::lora::{mat_from_row_major, mat_to_row_major};
use faer::{Mat, Scale};
use policy::graphs::{GATE_HIDDEN_DIM, GATE_TOKEN_DIM, GateWeights};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Gate parameters as faer matrices (biases as 1-row matrices, so Adam treats all alike).
#[derive(Clone, Debug, PartialEq)]
pub struct Gate {
    /// Per-token Linear, 16 × D_c.
    pub w1: Mat<f64>,
    /// Its bias, 1 × 16.
    pub b1: Mat<f64>,
    /// Hidden Linear, 32 × 16.
    pub w2: Mat<f64>,
    /// Its bias, 1 × 32.
    pub b2: Mat<f64>,
    /// Output Linear, 1 × 32.
    pub w3: Mat<f64>,
    /// Its bias, 1 × 1.
    pub b3: Mat<f64>,
}

/// Stage 2 settings, as [`FlowCorrectConfig::training`] derives them from the configuration
/// (where their defaults live).
///
/// [`FlowCorrectConfig::training`]: super::config::FlowCorrectConfig::training
#[derive(Clone, Debug, PartialEq)]
pub struct GateConfig {
    /// Weight λ of the ambiguity penalty α(1 − α).
    pub lambda: f64,
    /// Passes over the data (one Adam step each, full batch).
    pub epochs: usize,
    /// Adam settings.
    pub adam: AdamConfig,
    /// Weigh the two classes equally (corrections are usually the minority).
    pub balance_classes: bool,
    /// Seed of the gate's initialisation (used by the caller that creates it).
    pub seed: u64,
}

/// Cached values of one gate forward pass.
struct GateCache {
    pre1: Mat<f64>,
    pooled: Vec<f64>,
    pre2: Vec<f64>,
    alpha: f64,
}

fn relu(x: f64) -> f64 {
    x.max(0.0)
}

impl Gate {
    /// He-initialised gate for condition tokens of size `d_cond`.
    pub fn new(d_cond: usize, rng: &mut impl Rng) -> Self {
        let init = |rows: usize, cols: usize, rng: &mut dyn rand::RngCore| {
            let n = Normal::new(0.0, (2.0 / cols as f64).sqrt()).expect("positive std");
            Mat::from_fn(rows, cols, |_, _| n.sample(rng))
        };
        Self {
            w1: init(GATE_TOKEN_DIM, d_cond, rng),
            b1: Mat::zeros(1, GATE_TOKEN_DIM),
            w2: init(GATE_HIDDEN_DIM, GATE_TOKEN_DIM, rng),
            b2: Mat::zeros(1, GATE_HIDDEN_DIM),
            w3: init(1, GATE_HIDDEN_DIM, rng),
            b3: Mat::zeros(1, 1),
        }
    }

    /// Condition token size D_c.
    pub fn d_cond(&self) -> usize {
        self.w1.ncols()
    }

    /// From the shared f32 definition.
    pub fn from_weights(w: &GateWeights) -> anyhow::Result<Self> {
        w.check().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(w.is_finite(), "gate weights contain NaN or infinity");
        Ok(Self {
            w1: mat_from_row_major(&w.w1, GATE_TOKEN_DIM, w.d_cond),
            b1: mat_from_row_major(&w.b1, 1, GATE_TOKEN_DIM),
            w2: mat_from_row_major(&w.w2, GATE_HIDDEN_DIM, GATE_TOKEN_DIM),
            b2: mat_from_row_major(&w.b2, 1, GATE_HIDDEN_DIM),
            w3: mat_from_row_major(&w.w3, 1, GATE_HIDDEN_DIM),
            b3: mat_from_row_major(&w.b3, 1, 1),
        })
    }

    /// To the shared f32 definition (for `gate_graph`).
    pub fn to_weights(&self) -> GateWeights {
        GateWeights {
            d_cond: self.d_cond(),
            w1: mat_to_row_major(&self.w1),
            b1: mat_to_row_major(&self.b1),
            w2: mat_to_row_major(&self.w2),
            b2: mat_to_row_major(&self.b2),
            w3: mat_to_row_major(&self.w3),
            b3: mat_to_row_major(&self.b3),
        }
    }

    /// Parameters in a fixed order.
    pub fn params(&self) -> [&Mat<f64>; 6] {
        [&self.w1, &self.b1, &self.w2, &self.b2, &self.w3, &self.b3]
    }

    /// Mutable parameters in the same order.
    pub fn params_mut(&mut self) -> [&mut Mat<f64>; 6] {
        [
            &mut self.w1,
            &mut self.b1,
            &mut self.w2,
            &mut self.b2,
            &mut self.w3,
            &mut self.b3,
        ]
    }

    /// Number of trainable values.
    pub fn parameter_count(&self) -> usize {
        self.params().iter().map(|m| m.nrows() * m.ncols()).sum()
    }

    fn forward_cached(&self, cond: &[f32]) -> GateCache {
        let c = self.d_cond();
        let x = mat_from_row_major(cond, cond.len() / c, c);
        let mut pre1 = &x * self.w1.transpose();
        for j in 0..GATE_TOKEN_DIM {
            for i in 0..pre1.nrows() {
                pre1[(i, j)] += self.b1[(0, j)];
            }
        }
        let tokens = pre1.nrows().max(1) as f64;
        let pooled: Vec<f64> = (0..GATE_TOKEN_DIM)
            .map(|j| (0..pre1.nrows()).map(|i| relu(pre1[(i, j)])).sum::<f64>() / tokens)
            .collect();
        let pre2: Vec<f64> = (0..GATE_HIDDEN_DIM)
            .map(|o| {
                self.b2[(0, o)]
                    + (0..GATE_TOKEN_DIM)
                        .map(|i| self.w2[(o, i)] * pooled[i])
                        .sum::<f64>()
            })
            .collect();
        let z = self.b3[(0, 0)]
            + (0..GATE_HIDDEN_DIM)
                .map(|i| self.w3[(0, i)] * relu(pre2[i]))
                .sum::<f64>();
        GateCache {
            pre1,
            pooled,
            pre2,
            alpha: 1.0 / (1.0 + (-z).exp()),
        }
    }

    /// α for one observation's condition tokens `cond[T][D_c]`.
    pub fn alpha(&self, cond: &[f32]) -> f64 {
        self.forward_cached(cond).alpha
    }

    /// Adds `dz · ∂z/∂ψ` into `grads` (same order as [`Gate::params`]).
    fn backward(&self, cond: &[f32], cache: &GateCache, dz: f64, grads: &mut [Mat<f64>; 6]) {
        let c = self.d_cond();
        let tokens = cache.pre1.nrows();
        grads[5][(0, 0)] += dz;
        let mut dpre2 = [0.0; GATE_HIDDEN_DIM];
        for (i, (dp, &pre)) in dpre2.iter_mut().zip(&cache.pre2).enumerate() {
            grads[4][(0, i)] += dz * relu(pre);
            *dp = if pre > 0.0 { dz * self.w3[(0, i)] } else { 0.0 };
        }
        let mut dpooled = [0.0; GATE_TOKEN_DIM];
        for (o, &dp) in dpre2.iter().enumerate() {
            grads[3][(0, o)] += dp;
            for (i, (dq, &q)) in dpooled.iter_mut().zip(&cache.pooled).enumerate() {
                grads[2][(o, i)] += dp * q;
                *dq += dp * self.w2[(o, i)];
            }
        }
        let x = mat_from_row_major(cond, tokens, c);
        let mut dpre1 = Mat::<f64>::zeros(tokens, GATE_TOKEN_DIM);
        for (j, &dq) in dpooled.iter().enumerate() {
            for t in 0..tokens {
                if cache.pre1[(t, j)] > 0.0 {
                    dpre1[(t, j)] = dq / tokens.max(1) as f64;
                    grads[1][(0, j)] += dpre1[(t, j)];
                }
            }
        }
        grads[0] += (dpre1.transpose() * &x) * Scale(1.0);
    }

    /// Loss `BCE(α, y) + λ·α(1 − α)` of one sample and its gradient with respect to z (the
    /// logit): `∂/∂z = (α − y) + λ·(1 − 2α)·α(1 − α)`.
    pub fn loss_and_dz(alpha: f64, y: bool, lambda: f64) -> (f64, f64) {
        let a = alpha.clamp(1e-12, 1.0 - 1e-12);
        let yf = if y { 1.0 } else { 0.0 };
        let bce = -(yf * a.ln() + (1.0 - yf) * (1.0 - a).ln());
        let loss = bce + lambda * a * (1.0 - a);
        let dz = (alpha - yf) + lambda * (1.0 - 2.0 * alpha) * alpha * (1.0 - alpha);
        (loss, dz)
    }

    /// Mean weighted loss and its gradients over (cond, y) pairs.
    pub fn loss_and_grads(
        &self,
        data: &[(&[f32], bool)],
        lambda: f64,
        balance: bool,
    ) -> (f64, [Mat<f64>; 6]) {
        let mut grads = self.params().map(|m| Mat::zeros(m.nrows(), m.ncols()));
        let pos = data.iter().filter(|(_, y)| *y).count();
        let neg = data.len() - pos;
        let weight = |y: bool| {
            if !balance || pos == 0 || neg == 0 {
                1.0 / data.len() as f64
            } else if y {
                0.5 / pos as f64
            } else {
                0.5 / neg as f64
            }
        };
        let mut total = 0.0;
        for (cond, y) in data {
            let cache = self.forward_cached(cond);
            let (l, dz) = Self::loss_and_dz(cache.alpha, *y, lambda);
            let w = weight(*y);
            total += w * l;
            self.backward(cond, &cache, w * dz, &mut grads);
        }
        (total, grads)
    }
}

/// What a stage 2 run did.
#[derive(Clone, Debug, PartialEq)]
pub struct GateReport {
    /// Loss per epoch.
    pub epoch_loss: Vec<f64>,
    /// Fraction of training samples on the right side of the threshold at the end.
    pub train_accuracy: f64,
}

/// Trains the gate on (cond, y) pairs, full batch. `progress(epoch, loss)` after each epoch.
pub fn train_gate(
    gate: &mut Gate,
    data: &[(&[f32], bool)],
    cfg: &GateConfig,
    threshold: f64,
    progress: &mut dyn FnMut(usize, f64),
) -> anyhow::Result<GateReport> {
    anyhow::ensure!(!data.is_empty(), "no samples for the gate");
    let c = gate.d_cond();
    for (i, (cond, _)) in data.iter().enumerate() {
        anyhow::ensure!(
            !cond.is_empty() && cond.len() % c == 0,
            "gate sample {i}: cond is not T×{c}"
        );
        anyhow::ensure!(
            cond.iter().all(|v| v.is_finite()),
            "gate sample {i}: NaN or infinity in cond"
        );
    }
    let shapes: Vec<(usize, usize)> = gate
        .params()
        .iter()
        .map(|m| (m.nrows(), m.ncols()))
        .collect();
    let mut adam = Adam::new(cfg.adam, &shapes);
    let mut epoch_loss = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        let (loss, grads) = gate.loss_and_grads(data, cfg.lambda, cfg.balance_classes);
        anyhow::ensure!(loss.is_finite(), "gate loss became {loss} at epoch {epoch}");
        let mut params = gate.params_mut();
        let g: Vec<&Mat<f64>> = grads.iter().collect();
        adam.step(&mut params, &g);
        epoch_loss.push(loss);
        progress(epoch, loss);
    }
    let right = data
        .iter()
        .filter(|(cond, y)| (gate.alpha(cond) > threshold) == *y)
        .count();
    Ok(GateReport {
        epoch_loss,
        train_accuracy: right as f64 / data.len() as f64,
    })
}
