//! The adapter package (design brief §6): `head.onnx` (the head with LoRA merged, W + s·B·A),
//! `gate.onnx`, `lora.safetensors` (A, B and the gate's weights, so training can continue) and
//! `adapter.toml` with the hashes and a training summary, written atomically.

use super::gate::Gate;
use super::lora::{HeadMats, Lora, mat_from_row_major, mat_to_row_major};
use anyhow::Context;
use faer::Mat;
use policy::graphs::{GATE_HIDDEN_DIM, GATE_TOKEN_DIM, gate_graph, head_graph};
use policy::onnx_graph::to_bytes;
use policy::package::{
    ADAPTER_FORMAT, ADAPTER_MANIFEST, AdapterFiles, AdapterManifest, FileEntry, LoraSettings,
    sha256_hex, write_sealed_package,
};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// File names inside an adapter package.
pub const HEAD_FILE: &str = "head.onnx";
/// Gate graph file.
pub const GATE_FILE: &str = "gate.onnx";
/// LoRA and gate weights file.
pub const LORA_FILE: &str = "lora.safetensors";

/// Everything an adapter package is made from.
pub struct AdapterContents<'a> {
    /// sha256 of the base policy's `policy.toml`.
    pub base_policy_sha256: &'a str,
    /// Adapter version (increasing per training run).
    pub version: u32,
    /// The base head.
    pub head: &'a HeadMats,
    /// The trained LoRA factors.
    pub lora: &'a Lora,
    /// The trained gate.
    pub gate: &'a Gate,
    /// Prediction horizon H (head graph's fixed dimension).
    pub horizon: usize,
    /// Condition tokens T (gate graph's fixed dimension).
    pub cond_tokens: usize,
    /// Gate threshold.
    pub gate_threshold: f32,
    /// Training summary for the manifest.
    pub training: toml::Table,
    /// Signs the manifest (`adapter.toml.sig` in the package), when set.
    pub signer: Option<&'a policy::signing::AdapterSigner>,
}

fn f32_bytes(m: &Mat<f64>) -> Vec<u8> {
    mat_to_row_major(m)
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

/// Names of the tensors in `lora.safetensors`, with the matrix each comes from.
fn named<'a>(lora: &'a Lora, gate: &'a Gate) -> [(&'static str, &'a Mat<f64>); 10] {
    [
        ("lora.linear1.A", &lora.a1),
        ("lora.linear1.B", &lora.b1),
        ("lora.linear2.A", &lora.a2),
        ("lora.linear2.B", &lora.b2),
        ("gate.token.weight", &gate.w1),
        ("gate.token.bias", &gate.b1),
        ("gate.hidden.weight", &gate.w2),
        ("gate.hidden.bias", &gate.b2),
        ("gate.out.weight", &gate.w3),
        ("gate.out.bias", &gate.b3),
    ]
}

/// `lora.safetensors` bytes: f32 tensors, rank and scale in the metadata.
pub fn lora_to_safetensors(lora: &Lora, gate: &Gate) -> anyhow::Result<Vec<u8>> {
    let tensors = named(lora, gate);
    let bytes: Vec<Vec<u8>> = tensors.iter().map(|(_, m)| f32_bytes(m)).collect();
    let mut views = Vec::with_capacity(tensors.len());
    for ((name, m), b) in tensors.iter().zip(&bytes) {
        views.push((
            name.to_string(),
            TensorView::new(Dtype::F32, vec![m.nrows(), m.ncols()], b)?,
        ));
    }
    let meta = HashMap::from([
        ("format".to_string(), "flowcorrect-lora/1".to_string()),
        ("rank".to_string(), lora.rank.to_string()),
        ("scale".to_string(), lora.scale.to_string()),
    ]);
    Ok(safetensors::serialize(views, Some(meta))?)
}

/// Reads LoRA factors and gate back from `lora.safetensors` bytes (to continue training).
pub fn lora_from_safetensors(bytes: &[u8]) -> anyhow::Result<(Lora, Gate)> {
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)?;
    let st = safetensors::SafeTensors::deserialize(bytes)?;
    let info = meta.metadata().clone().unwrap_or_default();
    let rank: usize = info
        .get("rank")
        .ok_or_else(|| anyhow::anyhow!("lora.safetensors: no rank in metadata"))?
        .parse()
        .context("lora.safetensors: rank in metadata")?;
    let scale: f64 = info
        .get("scale")
        .ok_or_else(|| anyhow::anyhow!("lora.safetensors: no scale in metadata"))?
        .parse()
        .context("lora.safetensors: scale in metadata")?;
    let get = |name: &str| -> anyhow::Result<Mat<f64>> {
        let t = st
            .tensor(name)
            .with_context(|| format!("lora.safetensors: {name}"))?;
        anyhow::ensure!(
            t.dtype() == Dtype::F32 && t.shape().len() == 2,
            "lora.safetensors: {name} must be a 2-D f32 tensor"
        );
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        anyhow::ensure!(
            v.iter().all(|x| x.is_finite()),
            "lora.safetensors: {name} has NaN or infinity"
        );
        Ok(mat_from_row_major(&v, t.shape()[0], t.shape()[1]))
    };
    let lora = Lora {
        rank,
        scale,
        a1: get("lora.linear1.A")?,
        b1: get("lora.linear1.B")?,
        a2: get("lora.linear2.A")?,
        b2: get("lora.linear2.B")?,
    };
    let d = lora.a1.ncols();
    lora.check(d, lora.b2.nrows())?;
    let gate = Gate {
        w1: get("gate.token.weight")?,
        b1: get("gate.token.bias")?,
        w2: get("gate.hidden.weight")?,
        b2: get("gate.hidden.bias")?,
        w3: get("gate.out.weight")?,
        b3: get("gate.out.bias")?,
    };
    gate.to_weights()
        .check()
        .map_err(anyhow::Error::msg)
        .context("lora.safetensors: gate")?;
    debug_assert_eq!(gate.w2.shape(), (GATE_HIDDEN_DIM, GATE_TOKEN_DIM));
    Ok((lora, gate))
}

/// The merged head's ONNX bytes (`head_graph` of `W + s·B·A`).
pub fn merged_head_onnx(head: &HeadMats, lora: &Lora, horizon: usize) -> Vec<u8> {
    to_bytes(&head_graph(&head.merged(lora).to_weights(), horizon))
}

/// Writes the adapter package into `dir` (atomically replacing one there) and returns the
/// sha256 of its `adapter.toml`.
pub fn write_adapter(dir: &Path, c: &AdapterContents<'_>) -> anyhow::Result<String> {
    anyhow::ensure!(
        c.lora.is_finite(),
        "refusing to export non-finite LoRA factors"
    );
    let head = merged_head_onnx(c.head, c.lora, c.horizon);
    let gate = to_bytes(&gate_graph(&c.gate.to_weights(), c.cond_tokens));
    let lora = lora_to_safetensors(c.lora, c.gate)?;
    let files: [(&str, &[u8]); 3] = [(HEAD_FILE, &head), (GATE_FILE, &gate), (LORA_FILE, &lora)];
    let entry = |name: &str, bytes: &[u8]| FileEntry {
        file: name.to_string(),
        sha256: sha256_hex(bytes),
    };
    let manifest = AdapterManifest {
        format: ADAPTER_FORMAT.to_string(),
        version: c.version,
        base_policy_sha256: c.base_policy_sha256.to_string(),
        lora: LoraSettings {
            rank: c.lora.rank,
            scale: c.lora.scale as f32,
        },
        gate_threshold: c.gate_threshold,
        files: AdapterFiles {
            head: entry(HEAD_FILE, &head),
            gate: entry(GATE_FILE, &gate),
            lora: entry(LORA_FILE, &lora),
        },
        training: c.training.clone(),
    };
    let text = toml::to_string(&manifest)?;
    let seal = c.signer.map(|s| move |m: &[u8]| s.seal(m));
    let seal_ref = seal.as_ref().map(|f| f as policy::package::Seal<'_>);
    let sha = write_sealed_package(dir, ADAPTER_MANIFEST, &files, |_| text, seal_ref)?;
    Ok(sha)
}
