//! Writing and reading policy packages.

use super::{encoder_graph, trunk_graph};
use crate::dataset::Normalization;
use crate::policy::{PolicyConfig, PolicyModel};
use anyhow::Context;
use policy::graphs::head_graph;
use policy::onnx_graph::to_bytes;
use policy::package::{
    POLICY_FORMAT, POLICY_MANIFEST, PolicyDims, PolicyFiles, PolicyManifest, PolicyPackage,
    sha256_hex, write_package,
};
use std::path::Path;

/// File of the candle weights inside a package.
pub const WEIGHTS_FILE: &str = "weights.safetensors";

/// The three graphs of a package, serialised.
pub struct ExportedGraphs {
    /// `encoder.onnx`.
    pub encoder: Vec<u8>,
    /// `trunk.onnx`.
    pub trunk: Vec<u8>,
    /// `head.onnx`.
    pub head: Vec<u8>,
}

/// Builds the three ONNX graphs from the model's weights.
pub fn export_graphs(model: &PolicyModel) -> anyhow::Result<ExportedGraphs> {
    let cfg = &model.config;
    let head = model.head.weights()?;
    head.check().map_err(anyhow::Error::msg)?;
    if !head.is_finite() {
        anyhow::bail!("head weights are not finite");
    }
    Ok(ExportedGraphs {
        encoder: to_bytes(&encoder_graph(&model.encoder, cfg)?),
        trunk: to_bytes(&trunk_graph(&model.trunk, cfg)?),
        head: to_bytes(&head_graph(&head, PolicyConfig::HORIZON)),
    })
}

/// The package's dimensions for `cfg`.
pub fn policy_dims(cfg: &PolicyConfig) -> PolicyDims {
    PolicyDims {
        obs_frames: PolicyConfig::OBS_FRAMES,
        points_per_frame: cfg.points_per_frame,
        horizon: PolicyConfig::HORIZON,
        action_dim: PolicyConfig::ACTION_DIM,
        proprio_dim: PolicyConfig::PROPRIO_DIM,
        cond_tokens: cfg.cond_tokens(),
        cond_dim: cfg.cond_dim(),
        hidden_dim: cfg.hidden_dim,
    }
}

/// Writes the policy package of `model` to `dir` (atomically, replacing an older one) and
/// returns the sha256 of its `policy.toml`. `training` is the free-form training summary; the
/// architecture and the weights file are added to it.
pub fn write_policy_package(
    dir: &Path,
    name: &str,
    model: &PolicyModel,
    norm: &Normalization,
    mut training: toml::Table,
) -> anyhow::Result<String> {
    let graphs = export_graphs(model)?;
    let weights = model.to_safetensors()?;
    training.insert("architecture".into(), toml::Value::try_from(&model.config)?);
    training.insert(
        "parameters".into(),
        toml::Value::Integer(model.parameter_count() as i64),
    );
    training.insert("weights_file".into(), WEIGHTS_FILE.into());
    training.insert("weights_sha256".into(), sha256_hex(&weights).into());
    let cfg = model.config.clone();
    let stats = norm.to_stats();
    let files: [(&str, &[u8]); 4] = [
        ("encoder.onnx", &graphs.encoder),
        ("trunk.onnx", &graphs.trunk),
        ("head.onnx", &graphs.head),
        (WEIGHTS_FILE, &weights),
    ];
    let mut err = None;
    let sha = write_package(dir, POLICY_MANIFEST, &files, |entry| {
        let manifest = PolicyManifest {
            format: POLICY_FORMAT.into(),
            name: name.into(),
            dims: policy_dims(&cfg),
            ode_steps: cfg.ode_steps,
            normalization: stats,
            files: PolicyFiles {
                encoder: entry("encoder.onnx"),
                trunk: entry("trunk.onnx"),
                head: entry("head.onnx"),
            },
            training,
        };
        toml::to_string(&manifest).unwrap_or_else(|e| {
            err = Some(e);
            String::new()
        })
    })?;
    if let Some(e) = err {
        anyhow::bail!("policy manifest: {e}");
    }
    Ok(sha)
}

/// Loads the candle model and normalisation of a package written by [`write_policy_package`]
/// (verifying every hash), for further training.
pub fn load_policy_model(
    dir: &Path,
) -> anyhow::Result<(PolicyModel, Normalization, PolicyPackage)> {
    let pkg = PolicyPackage::load(dir)?;
    let t = &pkg.manifest.training;
    let cfg: PolicyConfig = t
        .get("architecture")
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no training.architecture (not trained by this trainer)",
                dir.display()
            )
        })?
        .clone()
        .try_into()?;
    let file = t
        .get("weights_file")
        .and_then(|v| v.as_str())
        .unwrap_or(WEIGHTS_FILE);
    if file.contains('/') || file.contains("..") {
        anyhow::bail!(
            "{}: weights_file {file:?} must be a plain name",
            dir.display()
        );
    }
    let bytes = std::fs::read(dir.join(file))
        .with_context(|| format!("{}: cannot read the weights", dir.join(file).display()))?;
    let want = t
        .get("weights_sha256")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    if sha256_hex(&bytes) != want {
        anyhow::bail!(
            "{}: sha256 does not match the manifest (file changed or corrupt)",
            dir.join(file).display()
        );
    }
    let model = PolicyModel::from_safetensors(&cfg, &bytes)?;
    let norm = Normalization::from_stats(&pkg.manifest.normalization)
        .ok_or_else(|| anyhow::anyhow!("{}: normalisation statistics unusable", dir.display()))?;
    Ok((model, norm, pkg))
}
