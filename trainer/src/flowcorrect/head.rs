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

/// `e^x` without a libm call, so loops over slices of it vectorise: `x = n·ln 2 + r` with
/// `|r| ≤ ln 2 / 2`, a degree-13 Taylor polynomial for `e^r` (truncation below 2e-17 relative),
/// `2^n` put into the exponent bits. Rounding uses the 1.5·2⁵² trick and the integer `n` is read
/// from the same bits, so no float→int conversion (which SSE2 lacks for f64) is needed.
/// Inputs are clamped to ±700 (the result stays finite and normal); within 4 ulp of `f64::exp`.
#[inline(always)]
fn exp_vectorisable(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let x = x.clamp(-700.0, 700.0);
    let k = x * std::f64::consts::LOG2_E + MAGIC;
    let n = k - MAGIC;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Horner from the 13th coefficient down.
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    let ni = (k.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    let pow2 = f64::from_bits((ni.wrapping_add(1023) << 52) as u64);
    p * pow2
}

/// `tanh y = 1 − 2 / (e^{2y} + 1)` on [`exp_vectorisable`]; `|y|` beyond 20 is ±1 to f64
/// precision. The absolute error is a few 1e-16 everywhere (relative near 0 it is worse, but
/// GELU only uses `1 ± t` and `1 − t²`).
#[inline(always)]
fn tanh_vectorisable(y: f64) -> f64 {
    let y = y.clamp(-20.0, 20.0);
    1.0 - 2.0 / (exp_vectorisable(2.0 * y) + 1.0)
}

#[inline(always)]
fn gelu_inner(x: f64) -> f64 {
    GELU_C * (x + GELU_K * x * x * x)
}

/// GELU with the tanh approximation, f64.
pub fn gelu(x: f64) -> f64 {
    0.5 * x * (1.0 + tanh_vectorisable(gelu_inner(x)))
}

/// d GELU / dx.
pub fn gelu_grad(x: f64) -> f64 {
    let t = tanh_vectorisable(gelu_inner(x));
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * GELU_C * (1.0 + 3.0 * GELU_K * x * x)
}

/// Column `j` of an owned matrix as a slice (faer stores owned columns contiguously), so the
/// element-wise loops over it vectorise.
fn column(m: &Mat<f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("an owned column is contiguous")
        .as_slice()
}

/// [`column`], writable.
fn column_mut(m: &mut Mat<f64>, j: usize) -> &mut [f64] {
    m.col_mut(j)
        .try_as_col_major_mut()
        .expect("an owned column is contiguous")
        .as_slice_mut()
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
    let mut h = Mat::zeros(z1.nrows(), z1.ncols());
    for j in 0..z1.ncols() {
        for (o, &z) in column_mut(&mut h, j).iter_mut().zip(column(&z1, j)) {
            *o = gelu(z);
        }
    }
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
    let mut dz1 = Mat::zeros(dh.nrows(), dh.ncols());
    for j in 0..dh.ncols() {
        let (g, z) = (column(&dh, j), column(&cache.z1, j));
        for ((o, &g), &z) in column_mut(&mut dz1, j).iter_mut().zip(g).zip(z) {
            *o = g * gelu_grad(z);
        }
    }
    // First layer: z1 += s · u1 B1ᵀ, u1 = r A1ᵀ.
    grads.b1 += (dz1.transpose() * &cache.u1) * Scale(s);
    let du1 = (&dz1 * &lora.b1) * Scale(s);
    grads.a1 += du1.transpose() * &cache.r;
}

/// Row-major f32 tokens (`tokens × d`) to a faer matrix.
pub fn tokens(data: &[f32], d: usize) -> Mat<f64> {
    super::lora::mat_from_row_major(data, data.len() / d, d)
}
