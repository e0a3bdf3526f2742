//! The head's forward and backward pass with LoRA on both Linear layers, in faer:
//!
//! ```text
//! r  = x / sqrt(mean(x²) + ε) ⊙ g
//! z1 = r W1ᵀ + b1 + s·(r A1ᵀ) B1ᵀ,   h = GELU_tanh(z1)
//! v  = h W2ᵀ + b2 + s·(h A2ᵀ) B2ᵀ
//! ```
//!
//! Rows are tokens. The backward pass gives the gradients of the four LoRA factors only (the
//! head and the trunk are frozen in FlowCorrect).

use super::lora::{HeadMats, Lora, LoraGrads};
use faer::{Mat, Scale};
use policy::graphs::RMS_EPS;

const GELU_C: f64 = 0.797_884_560_802_865_4; // sqrt(2/π)
const GELU_K: f64 = 0.044715;

/// GELU with the tanh approximation, f64.
pub fn gelu(x: f64) -> f64 {
    0.5 * x * (1.0 + (GELU_C * (x + GELU_K * x * x * x)).tanh())
}

/// d GELU / dx.
pub fn gelu_grad(x: f64) -> f64 {
    let t = (GELU_C * (x + GELU_K * x * x * x)).tanh();
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * GELU_C * (1.0 + 3.0 * GELU_K * x * x)
}

/// Intermediate values of a forward pass, kept for the backward pass.
#[derive(Clone, Debug)]
pub struct HeadCache {
    /// Normalised, gained input r (tokens × d).
    pub r: Mat<f64>,
    /// r A1ᵀ (tokens × rank).
    pub u1: Mat<f64>,
    /// Pre-activation z1 (tokens × d).
    pub z1: Mat<f64>,
    /// h = GELU(z1) (tokens × d).
    pub h: Mat<f64>,
    /// h A2ᵀ (tokens × rank).
    pub u2: Mat<f64>,
}

/// RMSNorm of each row of `x` times the gain.
fn rms_norm(x: &Mat<f64>, gain: &[f64]) -> Mat<f64> {
    let d = x.ncols();
    let mut r = x.clone();
    for i in 0..x.nrows() {
        let ms = (0..d).map(|j| x[(i, j)] * x[(i, j)]).sum::<f64>() / d as f64;
        let inv = 1.0 / (ms + RMS_EPS as f64).sqrt();
        for (j, g) in gain.iter().enumerate().take(d) {
            r[(i, j)] = x[(i, j)] * inv * g;
        }
    }
    r
}

fn add_bias(m: &mut Mat<f64>, b: &[f64]) {
    for (j, bj) in b.iter().enumerate().take(m.ncols()) {
        for i in 0..m.nrows() {
            m[(i, j)] += bj;
        }
    }
}

/// Forward pass of the adapted head on `x` (tokens × d); `lora = None` is the base head.
/// Returns the velocity (tokens × out) and the cache for [`backward`].
pub fn forward(head: &HeadMats, lora: Option<&Lora>, x: &Mat<f64>) -> (Mat<f64>, HeadCache) {
    let r = rms_norm(x, &head.gain);
    let mut z1 = &r * head.w1.transpose();
    add_bias(&mut z1, &head.b1);
    let u1 = match lora {
        Some(l) => {
            let u1 = &r * l.a1.transpose();
            z1 += (&u1 * l.b1.transpose()) * Scale(l.scale);
            u1
        }
        None => Mat::zeros(x.nrows(), 0),
    };
    let h = Mat::from_fn(z1.nrows(), z1.ncols(), |i, j| gelu(z1[(i, j)]));
    let mut v = &h * head.w2.transpose();
    add_bias(&mut v, &head.b2);
    let u2 = match lora {
        Some(l) => {
            let u2 = &h * l.a2.transpose();
            v += (&u2 * l.b2.transpose()) * Scale(l.scale);
            u2
        }
        None => Mat::zeros(x.nrows(), 0),
    };
    (v, HeadCache { r, u1, z1, h, u2 })
}

/// Backward pass: given ∂L/∂v (tokens × out) for the forward pass that produced `cache`, adds
/// the LoRA factors' gradients into `grads`.
pub fn backward(
    head: &HeadMats,
    lora: &Lora,
    cache: &HeadCache,
    dv: &Mat<f64>,
    grads: &mut LoraGrads,
) {
    let s = lora.scale;
    // Second layer: v += s · u2 B2ᵀ, u2 = h A2ᵀ.
    grads.b2 += (dv.transpose() * &cache.u2) * Scale(s);
    let du2 = (dv * &lora.b2) * Scale(s);
    grads.a2 += du2.transpose() * &cache.h;
    let dh = dv * &head.w2 + &du2 * &lora.a2;
    let dz1 = Mat::from_fn(dh.nrows(), dh.ncols(), |i, j| {
        dh[(i, j)] * gelu_grad(cache.z1[(i, j)])
    });
    // First layer: z1 += s · u1 B1ᵀ, u1 = r A1ᵀ.
    grads.b1 += (dz1.transpose() * &cache.u1) * Scale(s);
    let du1 = (&dz1 * &lora.b1) * Scale(s);
    grads.a1 += du1.transpose() * &cache.r;
}

/// Row-major f32 tokens (`tokens × d`) to a faer matrix.
pub fn tokens(data: &[f32], d: usize) -> Mat<f64> {
    super::lora::mat_from_row_major(data, data.len() / d, d)
}
