//! What FlowCorrect needs from a base policy package: the head's weights (read back from
//! `head.onnx`), the trunk in ONNX Runtime, the action normaliser.

use super::lora::HeadMats;
use super::trunk::OrtTrunk;
use anyhow::Context;
use onnx_protobuf::ModelProto;
use policy::graphs::HeadWeights;
use policy::package::PolicyPackage;
use protobuf::Message;
use shm_types::dims::ACTION_DIM;
use shm_types::normalization::Normalizer;

fn initializer(model: &ModelProto, prefix: &str) -> anyhow::Result<(Vec<i64>, Vec<f32>)> {
    let g = model
        .graph
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("head.onnx has no graph"))?;
    let mut found = g.initializer.iter().filter(|t| {
        t.name
            .strip_prefix(prefix)
            .is_some_and(|rest| rest.is_empty() || rest.starts_with('_'))
    });
    let t = found
        .next()
        .ok_or_else(|| anyhow::anyhow!("head.onnx: no initializer named {prefix}*"))?;
    anyhow::ensure!(
        found.next().is_none(),
        "head.onnx: several initializers named {prefix}*"
    );
    let data = if !t.float_data.is_empty() {
        t.float_data.clone()
    } else {
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let n: i64 = t.dims.iter().product();
    anyhow::ensure!(
        n as usize == data.len(),
        "head.onnx: {} has {} values for shape {:?}",
        t.name,
        data.len(),
        t.dims
    );
    Ok((t.dims.clone(), data))
}

fn untranspose(wt: &[f32], inp: usize, out: usize) -> Vec<f32> {
    let mut w = vec![0.0; inp * out];
    for i in 0..inp {
        for o in 0..out {
            w[o * inp + i] = wt[i * out + o];
        }
    }
    w
}

/// The head's weights from a `head.onnx` written by `policy::graphs::head_graph`
/// (initializers `rms_weight`, `linear{1,2}.weight_t` (in × out), `linear{1,2}.bias`).
pub fn head_from_onnx(bytes: &[u8]) -> anyhow::Result<HeadWeights> {
    let model = ModelProto::parse_from_bytes(bytes).context("head.onnx is not an ONNX model")?;
    let (_, rms_weight) = initializer(&model, "rms_weight")?;
    let (s1, w1t) = initializer(&model, "linear1.weight_t")?;
    let (_, b1) = initializer(&model, "linear1.bias")?;
    let (s2, w2t) = initializer(&model, "linear2.weight_t")?;
    let (_, b2) = initializer(&model, "linear2.bias")?;
    anyhow::ensure!(
        s1.len() == 2 && s2.len() == 2,
        "head.onnx: Linear weights must be 2-D"
    );
    let (d, out) = (s1[0] as usize, s2[1] as usize);
    let w = HeadWeights {
        d,
        out,
        rms_weight,
        w1: untranspose(&w1t, d, s1[1] as usize),
        b1,
        w2: untranspose(&w2t, s2[0] as usize, out),
        b2,
    };
    w.check().map_err(anyhow::Error::msg).context("head.onnx")?;
    anyhow::ensure!(w.is_finite(), "head.onnx: NaN or infinity in the weights");
    Ok(w)
}

/// A base policy opened for FlowCorrect training.
pub struct BasePolicy {
    /// The verified package.
    pub package: PolicyPackage,
    /// Its head.
    pub head: HeadMats,
    /// Its action normaliser.
    pub actions: Normalizer<ACTION_DIM>,
}

impl BasePolicy {
    /// Loads and verifies the package at `dir`.
    pub fn load(dir: &std::path::Path) -> anyhow::Result<Self> {
        let package = PolicyPackage::load(dir)?;
        let w = head_from_onnx(&package.head)?;
        anyhow::ensure!(
            w.d == package.manifest.dims.hidden_dim && w.out == package.manifest.dims.action_dim,
            "head.onnx is {}→{}, policy.toml says {}→{}",
            w.d,
            w.out,
            package.manifest.dims.hidden_dim,
            package.manifest.dims.action_dim
        );
        let n = &package.manifest.normalization;
        let arr = |v: &[f32]| -> anyhow::Result<[f32; ACTION_DIM]> {
            v.try_into()
                .map_err(|_| anyhow::anyhow!("normalization: need {ACTION_DIM} action bounds"))
        };
        let actions = Normalizer::new(arr(&n.action_min)?, arr(&n.action_max)?)
            .ok_or_else(|| anyhow::anyhow!("normalization: invalid action bounds"))?;
        Ok(Self {
            head: HeadMats::from_weights(&w)?,
            actions,
            package,
        })
    }

    /// The trunk in an ONNX Runtime session with `threads` intra-op threads, `max_rows` samples
    /// per call.
    pub fn trunk(&self, threads: usize, max_rows: usize) -> anyhow::Result<OrtTrunk> {
        OrtTrunk::new(
            &self.package.trunk,
            &self.package.manifest.dims,
            threads,
            max_rows,
        )
    }
}
