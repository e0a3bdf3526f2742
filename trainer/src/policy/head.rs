//! The MLP head, where FlowCorrect's LoRA attaches: `RMSNorm → Linear(d,d) → GELU(tanh) →
//! Linear(d,A)`, exactly `policy::graphs::head_graph` (same ε, same GELU approximation).

use super::layers::{Linear, rms_norm};
use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};
use policy::graphs::{HeadWeights, RMS_EPS};

/// The head's layers.
#[derive(Clone, Debug)]
pub struct Head {
    /// RMSNorm gain `[d]`.
    pub rms_weight: Tensor,
    /// First Linear `d → d`.
    pub linear1: Linear,
    /// Second Linear `d → A` (zero-initialised, as in ManiFlow).
    pub linear2: Linear,
}

impl Head {
    /// Fresh head of width `d` and output `a`.
    pub fn new(vb: VarBuilder, d: usize, a: usize) -> Result<Self> {
        Ok(Self {
            rms_weight: vb.get_with_hints(d, "rms.weight", Init::Const(1.0))?,
            linear1: Linear::new(vb.pp("linear1"), d, d)?,
            linear2: Linear::zeros(vb.pp("linear2"), d, a)?,
        })
    }

    /// `hidden [B,H,d]` → `velocity [B,H,A]`.
    pub fn forward(&self, hidden: &Tensor) -> Result<Tensor> {
        let r = rms_norm(hidden, &self.rms_weight, RMS_EPS as f64)?;
        self.linear2.forward(&self.linear1.forward(&r)?.gelu()?)
    }

    /// The weights in the layout of `policy::graphs::HeadWeights`.
    pub fn weights(&self) -> Result<HeadWeights> {
        let (d, _) = self.linear1.dims();
        let (_, out) = self.linear2.dims();
        Ok(HeadWeights {
            d,
            out,
            rms_weight: self.rms_weight.to_vec1()?,
            w1: self.linear1.weight_vec()?,
            b1: self.linear1.bias_vec()?,
            w2: self.linear2.weight_vec()?,
            b2: self.linear2.bias_vec()?,
        })
    }
}
