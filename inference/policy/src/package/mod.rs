//! Policy and adapter packages on disk (design brief §6): folders with a TOML manifest that
//! records the sha256 of every file, written atomically and verified before use.
//!
//! - Policy package: `policy.toml`, `encoder.onnx`, `trunk.onnx`, `head.onnx`.
//! - Adapter package: `adapter.toml`, `head.onnx` (LoRA merged), `gate.onnx`, `lora.safetensors`.
//!
//! A package's id is the sha256 of its manifest file, which covers every other file through the
//! hashes it records.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

mod write;
pub use write::{Seal, write_package, write_sealed_package};

/// Format tag of policy manifests.
pub const POLICY_FORMAT: &str = "flowcorrect-policy/1";
/// Format tag of adapter manifests.
pub const ADAPTER_FORMAT: &str = "flowcorrect-adapter/1";
/// Manifest file name of a policy package.
pub const POLICY_MANIFEST: &str = "policy.toml";
/// Manifest file name of an adapter package.
pub const ADAPTER_MANIFEST: &str = "adapter.toml";

/// What went wrong with a package. Every message names the file and what to do.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The manifest is not valid TOML of the expected shape.
    #[error("{path}: not a valid manifest: {message}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The manifest's format tag is not the one this build reads.
    #[error("{path}: format {found:?}, this build reads {expected:?}")]
    Format {
        /// The manifest file.
        path: PathBuf,
        /// Tag found.
        found: String,
        /// Tag expected.
        expected: &'static str,
    },
    /// A file's content does not match the hash its manifest records.
    #[error(
        "{path}: sha256 {actual} does not match the manifest's {expected} (file changed or corrupt)"
    )]
    HashMismatch {
        /// The file.
        path: PathBuf,
        /// Hash in the manifest.
        expected: String,
        /// Hash of the file.
        actual: String,
    },
    /// The manifest is well-formed but inconsistent (dimensions, ranges).
    #[error("{path}: {message}")]
    Invalid {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Hex sha256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// The 64-bit id of a package: the first 8 bytes of its manifest's sha256, big-endian.
pub fn id_from_sha256_hex(hex_digest: &str) -> u64 {
    let mut b = [0u8; 8];
    if let Ok(v) = hex::decode(hex_digest.get(..16).unwrap_or("")) {
        b.copy_from_slice(&v[..8]);
    }
    u64::from_be_bytes(b)
}

/// A file of a package and its hash.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    /// File name inside the package folder.
    pub file: String,
    /// Hex sha256 of the file.
    pub sha256: String,
}

/// Dimensions of a policy (what the graphs' shapes must agree with).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyDims {
    /// Observation frames K.
    pub obs_frames: usize,
    /// Points per frame M after downsampling.
    pub points_per_frame: usize,
    /// Prediction horizon H.
    pub horizon: usize,
    /// Policy-space action size (10).
    pub action_dim: usize,
    /// Proprioception size per frame (10).
    pub proprio_dim: usize,
    /// Condition tokens T (= K · M for the pointwise encoder).
    pub cond_tokens: usize,
    /// Condition token size D_c.
    pub cond_dim: usize,
    /// Trunk width d (the head's input size).
    pub hidden_dim: usize,
}

/// Per-dimension min/max statistics of the training data, for [−1, 1] normalisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalizationStats {
    /// Action minimum, per dimension.
    pub action_min: Vec<f32>,
    /// Action maximum, per dimension.
    pub action_max: Vec<f32>,
    /// Proprio minimum, per dimension.
    pub proprio_min: Vec<f32>,
    /// Proprio maximum, per dimension.
    pub proprio_max: Vec<f32>,
    /// Point xyz minimum.
    pub point_min: Vec<f32>,
    /// Point xyz maximum.
    pub point_max: Vec<f32>,
}

/// Files of a policy package.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFiles {
    /// `encoder.onnx`: points f32[B,K,M,3], proprio f32[B,K,P] → cond f32[B,T,D_c].
    pub encoder: FileEntry,
    /// `trunk.onnx`: x f32[B,H,A], t f32[B], dt f32[B], cond → hidden f32[B,H,d].
    pub trunk: FileEntry,
    /// `head.onnx`: hidden f32[B,H,d] → velocity f32[B,H,A].
    pub head: FileEntry,
}

/// `policy.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyManifest {
    /// [`POLICY_FORMAT`].
    pub format: String,
    /// Human-readable name (for example the task).
    pub name: String,
    /// Shapes.
    pub dims: PolicyDims,
    /// Default number of Euler steps.
    pub ode_steps: usize,
    /// Normalisation statistics.
    pub normalization: NormalizationStats,
    /// Files and their hashes.
    pub files: PolicyFiles,
    /// Training summary (free-form: data, epochs, losses, wall time).
    #[serde(default)]
    pub training: toml::Table,
}

/// LoRA settings of an adapter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoraSettings {
    /// Rank r.
    pub rank: usize,
    /// Scale s in `W + s · B A`.
    pub scale: f32,
}

/// Files of an adapter package.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdapterFiles {
    /// `head.onnx` with the LoRA factors merged.
    pub head: FileEntry,
    /// `gate.onnx`: cond f32[B,T,D_c] → alpha f32[B,1].
    pub gate: FileEntry,
    /// `lora.safetensors`: A, B and gate weights, so training can continue.
    pub lora: FileEntry,
}

/// `adapter.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdapterManifest {
    /// [`ADAPTER_FORMAT`].
    pub format: String,
    /// Version, increasing per trainer run.
    pub version: u32,
    /// sha256 of the `policy.toml` of the base policy this adapter applies to.
    pub base_policy_sha256: String,
    /// LoRA rank and scale.
    pub lora: LoraSettings,
    /// Gate threshold on α (0.5 by default).
    pub gate_threshold: f32,
    /// Files and their hashes.
    pub files: AdapterFiles,
    /// Training summary.
    #[serde(default)]
    pub training: toml::Table,
}

/// A verified policy package: manifest, its hash, and the bytes of each graph.
#[derive(Clone, Debug)]
pub struct PolicyPackage {
    /// Folder it was loaded from.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: PolicyManifest,
    /// sha256 of `policy.toml`.
    pub sha256: String,
    /// `encoder.onnx` bytes.
    pub encoder: Vec<u8>,
    /// `trunk.onnx` bytes.
    pub trunk: Vec<u8>,
    /// `head.onnx` bytes.
    pub head: Vec<u8>,
}

/// A verified adapter package.
#[derive(Clone, Debug)]
pub struct AdapterPackage {
    /// Folder it was loaded from.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: AdapterManifest,
    /// sha256 of `adapter.toml`.
    pub sha256: String,
    /// Merged `head.onnx` bytes.
    pub head: Vec<u8>,
    /// `gate.onnx` bytes.
    pub gate: Vec<u8>,
    /// `lora.safetensors` bytes.
    pub lora: Vec<u8>,
}

fn read(path: &Path) -> Result<Vec<u8>, PackageError> {
    std::fs::read(path).map_err(|source| PackageError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn read_verified(dir: &Path, entry: &FileEntry) -> Result<Vec<u8>, PackageError> {
    if entry.file.contains('/') || entry.file.contains("..") {
        return Err(PackageError::Invalid {
            path: dir.to_path_buf(),
            message: format!(
                "file name {:?} must be a plain name inside the package",
                entry.file
            ),
        });
    }
    let path = dir.join(&entry.file);
    let bytes = read(&path)?;
    let actual = sha256_hex(&bytes);
    if actual != entry.sha256 {
        return Err(PackageError::HashMismatch {
            path,
            expected: entry.sha256.clone(),
            actual,
        });
    }
    Ok(bytes)
}

fn parse<T: for<'de> Deserialize<'de>>(path: &Path, bytes: &[u8]) -> Result<T, PackageError> {
    let text = std::str::from_utf8(bytes).map_err(|e| PackageError::Manifest {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    toml::from_str(text).map_err(|e| PackageError::Manifest {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

impl PolicyManifest {
    /// Checks dimensions and statistics for consistency.
    pub fn validate(&self, path: &Path) -> Result<(), PackageError> {
        let bad = |message: String| {
            Err(PackageError::Invalid {
                path: path.to_path_buf(),
                message,
            })
        };
        if self.format != POLICY_FORMAT {
            return Err(PackageError::Format {
                path: path.to_path_buf(),
                found: self.format.clone(),
                expected: POLICY_FORMAT,
            });
        }
        let d = &self.dims;
        if d.action_dim != shm_types::dims::ACTION_DIM
            || d.horizon != shm_types::dims::H_PRED
            || d.obs_frames != shm_types::dims::K_OBS
        {
            return bad(format!(
                "dims K={} H={} A={} differ from this build's K={} H={} A={}",
                d.obs_frames,
                d.horizon,
                d.action_dim,
                shm_types::dims::K_OBS,
                shm_types::dims::H_PRED,
                shm_types::dims::ACTION_DIM
            ));
        }
        if d.points_per_frame == 0
            || d.cond_tokens == 0
            || d.cond_dim == 0
            || d.hidden_dim == 0
            || d.proprio_dim == 0
        {
            return bad("every dimension must be positive".into());
        }
        if !(1..=shm_types::dims::MAX_ODE_STEPS).contains(&self.ode_steps) {
            return bad(format!(
                "ode_steps {} outside 1..={}",
                self.ode_steps,
                shm_types::dims::MAX_ODE_STEPS
            ));
        }
        let n = &self.normalization;
        for (name, min, max, len) in [
            ("action", &n.action_min, &n.action_max, d.action_dim),
            ("proprio", &n.proprio_min, &n.proprio_max, d.proprio_dim),
            ("point", &n.point_min, &n.point_max, 3),
        ] {
            if min.len() != len || max.len() != len {
                return bad(format!("normalization {name}: need {len} values per bound"));
            }
            if min
                .iter()
                .zip(max.iter())
                .any(|(a, b)| !a.is_finite() || !b.is_finite() || b < a)
            {
                return bad(format!(
                    "normalization {name}: bounds must be finite with min <= max"
                ));
            }
        }
        Ok(())
    }
}

impl PolicyPackage {
    /// Reads and verifies a policy package folder.
    pub fn load(dir: &Path) -> Result<Self, PackageError> {
        let mpath = dir.join(POLICY_MANIFEST);
        let mbytes = read(&mpath)?;
        let manifest: PolicyManifest = parse(&mpath, &mbytes)?;
        manifest.validate(&mpath)?;
        Ok(Self {
            encoder: read_verified(dir, &manifest.files.encoder)?,
            trunk: read_verified(dir, &manifest.files.trunk)?,
            head: read_verified(dir, &manifest.files.head)?,
            sha256: sha256_hex(&mbytes),
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// 64-bit id (see [`id_from_sha256_hex`]).
    pub fn id(&self) -> u64 {
        id_from_sha256_hex(&self.sha256)
    }
}

impl AdapterPackage {
    /// Reads and verifies an adapter package folder (hashes and format; the base-policy match and
    /// the probe run are the loader's job).
    pub fn load(dir: &Path) -> Result<Self, PackageError> {
        let mpath = dir.join(ADAPTER_MANIFEST);
        let mbytes = read(&mpath)?;
        let manifest: AdapterManifest = parse(&mpath, &mbytes)?;
        if manifest.format != ADAPTER_FORMAT {
            return Err(PackageError::Format {
                path: mpath,
                found: manifest.format,
                expected: ADAPTER_FORMAT,
            });
        }
        if manifest.lora.rank == 0
            || !manifest.lora.scale.is_finite()
            || !(0.0..=1.0).contains(&manifest.gate_threshold)
        {
            return Err(PackageError::Invalid {
                path: mpath,
                message: "lora.rank must be positive, lora.scale finite, gate_threshold in [0, 1]"
                    .into(),
            });
        }
        Ok(Self {
            head: read_verified(dir, &manifest.files.head)?,
            gate: read_verified(dir, &manifest.files.gate)?,
            lora: read_verified(dir, &manifest.files.lora)?,
            sha256: sha256_hex(&mbytes),
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// 64-bit id (see [`id_from_sha256_hex`]).
    pub fn id(&self) -> u64 {
        id_from_sha256_hex(&self.sha256)
    }
}
