//! The whole policy: encoder, DiTX trunk and head over one set of candle variables, with
//! deterministic initialisation, Euler sampling, and safetensors save/load.

use super::config::PolicyConfig;
use super::encoder::PointEncoder;
use super::head::Head;
use super::trunk::Trunk;
use anyhow::Context;
use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};

/// The policy network and the variables it is made of.
pub struct PolicyModel {
    /// The architecture the variables were built for.
    pub config: PolicyConfig,
    /// Every trainable variable, by name.
    pub varmap: VarMap,
    /// Point-cloud encoder.
    pub encoder: PointEncoder,
    /// DiTX trunk.
    pub trunk: Trunk,
    /// MLP head.
    pub head: Head,
}

impl PolicyModel {
    /// A fresh model, initialised deterministically from `seed` (PyTorch-style uniform `±1/√in`
    /// for Linears, N(0, 0.02) for position embeddings, the adaLN-Zero modulations and the head's
    /// last Linear at zero, norm gains at one).
    pub fn new(config: &PolicyConfig, seed: u64) -> anyhow::Result<Self> {
        config.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let encoder = PointEncoder::new(vb.pp("encoder"), config)?;
        let trunk = Trunk::new(vb.pp("trunk"), config)?;
        let head = Head::new(vb.pp("head"), config.hidden_dim, PolicyConfig::ACTION_DIM)?;
        let model = Self {
            config: config.clone(),
            varmap,
            encoder,
            trunk,
            head,
        };
        model.reinitialise(seed)?;
        Ok(model)
    }

    /// Variables sorted by name.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let data = self
            .varmap
            .data()
            .lock()
            .expect("variable map lock poisoned");
        let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// Number of scalar parameters.
    pub fn parameter_count(&self) -> usize {
        self.named_vars().iter().map(|(_, v)| v.elem_count()).sum()
    }

    fn reinitialise(&self, seed: u64) -> Result<()> {
        let mut rng = StdRng::seed_from_u64(seed);
        let vars = self.named_vars();
        let fan_in = |name: &str| -> Option<usize> {
            let w = format!(
                "{}.weight",
                name.strip_suffix(".bias")
                    .or(name.strip_suffix(".weight"))?
            );
            vars.iter()
                .find(|(n, _)| *n == w)
                .and_then(|(_, v)| v.dims2().ok())
                .map(|(_, i)| i)
        };
        for (name, var) in &vars {
            let values: Vec<f32> = var.flatten_all()?.to_vec1()?;
            if values.iter().all(|v| *v == values[0]) {
                continue; // constant initialisation (zeros, ones): keep
            }
            let fresh: Vec<f32> = if name.ends_with("_pos") {
                let n = Normal::new(0.0f32, 0.02).expect("valid normal");
                (0..values.len()).map(|_| n.sample(&mut rng)).collect()
            } else {
                let fi = fan_in(name).unwrap_or(values.len().max(1));
                let bound = 1.0 / (fi as f32).sqrt();
                (0..values.len())
                    .map(|_| rng.random_range(-bound..bound))
                    .collect()
            };
            var.set(&Tensor::from_vec(fresh, var.shape(), &Device::Cpu)?)?;
        }
        Ok(())
    }

    /// Copies every variable's value from `other` (same config).
    pub fn copy_from(&self, other: &PolicyModel) -> Result<()> {
        for ((n1, v1), (n2, v2)) in self.named_vars().iter().zip(other.named_vars().iter()) {
            if n1 != n2 {
                candle_core::bail!("variable {n1} vs {n2}: models differ");
            }
            v1.set(&v2.as_tensor().copy()?)?;
        }
        Ok(())
    }

    /// `points [B,K,M,3]`, `proprio [B,K,P]` (normalised) → `cond [B,T,D_c]`.
    pub fn encode(&self, points: &Tensor, proprio: &Tensor) -> Result<Tensor> {
        self.encoder.forward(points, proprio)
    }

    /// `x [B,H,A]`, `t [B]`, `dt [B]`, `cond` → `hidden [B,H,d]`.
    pub fn hidden(&self, x: &Tensor, t: &Tensor, dt: &Tensor, cond: &Tensor) -> Result<Tensor> {
        self.trunk.forward(x, t, dt, cond)
    }

    /// The velocity `f(x, t, Δt, c)`: trunk then head.
    pub fn velocity(&self, x: &Tensor, t: &Tensor, dt: &Tensor, cond: &Tensor) -> Result<Tensor> {
        self.head.forward(&self.hidden(x, t, dt, cond)?)
    }

    /// Euler sampling `x_{n+1} = x_n + (1/N)·f(x_n, n/N, 1/N, c)` from `x0 [B,H,A]`; returns the
    /// normalised action chunk `[B,H,A]`.
    pub fn sample(&self, cond: &Tensor, x0: &Tensor, steps: usize) -> Result<Tensor> {
        let b = x0.dim(0)?;
        let dt = 1.0 / steps as f64;
        let dtt = Tensor::full(dt as f32, b, &Device::Cpu)?;
        let mut x = x0.clone();
        for n in 0..steps {
            let t = Tensor::full((n as f64 * dt) as f32, b, &Device::Cpu)?;
            x = (&x + (self.velocity(&x, &t, &dtt, cond)? * dt)?)?;
        }
        Ok(x)
    }

    /// Saves the variables as safetensors bytes.
    pub fn to_safetensors(&self) -> anyhow::Result<Vec<u8>> {
        let tensors: Vec<(String, Tensor)> = self
            .named_vars()
            .into_iter()
            .map(|(n, v)| (n, v.as_tensor().clone()))
            .collect();
        let data: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
            .iter()
            .map(|(n, t)| {
                let v: Vec<f32> = t.flatten_all()?.to_vec1()?;
                Ok((
                    n.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    t.dims().to_vec(),
                ))
            })
            .collect::<Result<_>>()?;
        let views = data
            .iter()
            .map(|(n, b, s)| {
                Ok((
                    n.clone(),
                    safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)?,
                ))
            })
            .collect::<std::result::Result<Vec<_>, safetensors::SafeTensorError>>()?;
        Ok(safetensors::serialize(views, None)?)
    }

    /// A model of `config` with the variables of safetensors bytes (every variable must be there
    /// with its shape).
    pub fn from_safetensors(config: &PolicyConfig, bytes: &[u8]) -> anyhow::Result<Self> {
        let model = Self::new(config, 0)?;
        let st = safetensors::SafeTensors::deserialize(bytes)?;
        for (name, var) in model.named_vars() {
            let view = st
                .tensor(&name)
                .with_context(|| format!("weights: {name}"))?;
            if view.dtype() != safetensors::Dtype::F32 || view.shape() != var.dims() {
                anyhow::bail!(
                    "weights: {name}: {:?} {:?}, need F32 {:?}",
                    view.dtype(),
                    view.shape(),
                    var.dims()
                );
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if values.iter().any(|v| !v.is_finite()) {
                anyhow::bail!("weights: {name} holds non-finite values");
            }
            var.set(&Tensor::from_vec(values, var.shape(), &Device::Cpu)?)?;
        }
        Ok(model)
    }
}
