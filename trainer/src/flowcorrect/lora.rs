//! LoRA factors on the two Linear layers of the head, and the head's weights in f64 (faer).
//!
//! The adapted layer is `W + s·B·A` with `A ∈ R^{r×in}`, `B ∈ R^{out×r}` (PyTorch layout,
//! `W[out][in]`). `B` starts at zero, so a fresh adapter is exactly the base head.

use faer::Mat;
use policy::graphs::HeadWeights;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The head's frozen weights as faer matrices (f64, so gradients check to 1e-3 against
/// finite differences).
#[derive(Clone, Debug)]
pub struct HeadMats {
    /// RMSNorm gain, d.
    pub gain: Vec<f64>,
    /// First Linear, d × d.
    pub w1: Mat<f64>,
    /// First bias, d.
    pub b1: Vec<f64>,
    /// Second Linear, out × d.
    pub w2: Mat<f64>,
    /// Second bias, out.
    pub b2: Vec<f64>,
}

/// Row-major `rows × cols` f32 slice to a faer matrix.
pub fn mat_from_row_major(data: &[f32], rows: usize, cols: usize) -> Mat<f64> {
    Mat::from_fn(rows, cols, |i, j| data[i * cols + j] as f64)
}

/// A faer matrix to a row-major f32 vector.
pub fn mat_to_row_major(m: &Mat<f64>) -> Vec<f32> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)] as f32);
        }
    }
    out
}

impl HeadMats {
    /// From the shared head definition (checked lengths).
    pub fn from_weights(w: &HeadWeights) -> anyhow::Result<Self> {
        w.check().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(w.is_finite(), "head weights contain NaN or infinity");
        let f = |v: &[f32]| v.iter().map(|x| *x as f64).collect::<Vec<_>>();
        Ok(Self {
            gain: f(&w.rms_weight),
            w1: mat_from_row_major(&w.w1, w.d, w.d),
            b1: f(&w.b1),
            w2: mat_from_row_major(&w.w2, w.out, w.d),
            b2: f(&w.b2),
        })
    }

    /// Input width d.
    pub fn d(&self) -> usize {
        self.w1.ncols()
    }

    /// Output width.
    pub fn out(&self) -> usize {
        self.w2.nrows()
    }

    /// Back to the shared f32 definition.
    pub fn to_weights(&self) -> HeadWeights {
        let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
        HeadWeights {
            d: self.d(),
            out: self.out(),
            rms_weight: f(&self.gain),
            w1: mat_to_row_major(&self.w1),
            b1: f(&self.b1),
            w2: mat_to_row_major(&self.w2),
            b2: f(&self.b2),
        }
    }

    /// The head with `lora` merged into both Linear layers: `W + s·B·A`.
    pub fn merged(&self, lora: &Lora) -> HeadMats {
        let s = lora.scale;
        let mut m = self.clone();
        m.w1 = &self.w1 + (&lora.b1 * &lora.a1) * faer::Scale(s);
        m.w2 = &self.w2 + (&lora.b2 * &lora.a2) * faer::Scale(s);
        m
    }
}

/// LoRA factors of both Linear layers of the head.
#[derive(Clone, Debug, PartialEq)]
pub struct Lora {
    /// Rank r.
    pub rank: usize,
    /// Scale s.
    pub scale: f64,
    /// First layer A, r × d.
    pub a1: Mat<f64>,
    /// First layer B, d × r.
    pub b1: Mat<f64>,
    /// Second layer A, r × d.
    pub a2: Mat<f64>,
    /// Second layer B, out × r.
    pub b2: Mat<f64>,
}

/// Gradients of the four LoRA factors (same shapes).
#[derive(Clone, Debug)]
pub struct LoraGrads {
    /// ∂L/∂A1.
    pub a1: Mat<f64>,
    /// ∂L/∂B1.
    pub b1: Mat<f64>,
    /// ∂L/∂A2.
    pub a2: Mat<f64>,
    /// ∂L/∂B2.
    pub b2: Mat<f64>,
}

impl LoraGrads {
    /// All-zero gradients for `lora`'s shapes.
    pub fn zeros_like(lora: &Lora) -> Self {
        let z = |m: &Mat<f64>| Mat::zeros(m.nrows(), m.ncols());
        Self {
            a1: z(&lora.a1),
            b1: z(&lora.b1),
            a2: z(&lora.a2),
            b2: z(&lora.b2),
        }
    }

    /// The four gradients, in the order of [`Lora::params_mut`].
    pub fn mats(&self) -> [&Mat<f64>; 4] {
        [&self.a1, &self.b1, &self.a2, &self.b2]
    }

    /// Mutable access in the same order.
    pub fn mats_mut(&mut self) -> [&mut Mat<f64>; 4] {
        [&mut self.a1, &mut self.b1, &mut self.a2, &mut self.b2]
    }
}

impl Lora {
    /// The standard LoRA start: A Gaussian with std `1/√d`, B zero (so the
    /// adapted head equals the base head).
    pub fn new(d: usize, out: usize, rank: usize, scale: f64, rng: &mut impl Rng) -> Self {
        let normal = Normal::new(0.0, 1.0 / (d as f64).sqrt()).expect("positive std");
        let a = |rng: &mut dyn rand::RngCore| Mat::from_fn(rank, d, |_, _| normal.sample(rng));
        Self {
            rank,
            scale,
            a1: a(rng),
            b1: Mat::zeros(d, rank),
            a2: a(rng),
            b2: Mat::zeros(out, rank),
        }
    }

    /// Number of trainable values.
    pub fn parameter_count(&self) -> usize {
        self.params().iter().map(|m| m.nrows() * m.ncols()).sum()
    }

    /// The four factors in a fixed order: A1, B1, A2, B2.
    pub fn params(&self) -> [&Mat<f64>; 4] {
        [&self.a1, &self.b1, &self.a2, &self.b2]
    }

    /// Mutable access in the same order.
    pub fn params_mut(&mut self) -> [&mut Mat<f64>; 4] {
        [&mut self.a1, &mut self.b1, &mut self.a2, &mut self.b2]
    }

    /// Whether every factor is finite.
    pub fn is_finite(&self) -> bool {
        self.params()
            .iter()
            .all(|m| m.col_iter().all(|c| c.iter().all(|v| v.is_finite())))
    }

    /// Checks the shapes against a head of width `d` and output `out`.
    pub fn check(&self, d: usize, out: usize) -> anyhow::Result<()> {
        let r = self.rank;
        let want = [(r, d), (d, r), (r, d), (out, r)];
        for (i, (m, (rows, cols))) in self.params().iter().zip(want).enumerate() {
            anyhow::ensure!(
                m.nrows() == rows && m.ncols() == cols,
                "LoRA factor {}: {}×{}, need {rows}×{cols}",
                ["A1", "B1", "A2", "B2"][i],
                m.nrows(),
                m.ncols()
            );
        }
        anyhow::ensure!(self.scale.is_finite(), "LoRA scale must be finite");
        Ok(())
    }
}
