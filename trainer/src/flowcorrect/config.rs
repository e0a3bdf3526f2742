//! The settings of `trainer correct` ([`FlowCorrectConfig`]), the input of the library entry
//! points [`correct`](super::command::correct) and [`run_correct`](super::command::run_correct).
//!
//! They are read from a TOML file (`trainer correct --config FILE`; every key optional, unknown
//! keys refused) or built in code, and the command line's flags override single keys. Every
//! default lives here, in the `Default` implementations below; the training settings of both
//! stages ([`AdapterTrainingConfig`]) are derived from them by
//! [`FlowCorrectConfig::training`]. `trainer correct --help` prints the defaults as such a
//! file ([`FlowCorrectConfig::to_toml`]).

use super::adam::AdamConfig;
use super::flow_edit::FlowEditConfig;
use super::gate::GateConfig;
use super::train::AdapterTrainingConfig;
use super::trunk::auto_rows;
use crate::dataset::corrections::Selection;
use policy::package::PolicyDims;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Everything `trainer correct` needs: where the data, the base policy and the adapter are,
/// which episodes to use, both stages' settings, and how to run (threads, progress,
/// announcement). `Default` is what `trainer correct` uses when no file or flag says
/// otherwise, with the three folders unset (empty); [`FlowCorrectConfig::new`] sets them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowCorrectConfig {
    /// Folder of episode files (corrected rollouts and successful rollouts); required.
    pub data: PathBuf,
    /// Base policy package folder; required.
    pub base: PathBuf,
    /// Adapter package folder to write; required.
    pub out: PathBuf,
    /// Which episodes of `data` to use, and at most how many anchor samples.
    pub selection: Selection,
    /// Stage 1, the LoRA flow edit.
    pub flow_edit: FlowEditSettings,
    /// Stage 2, the gate.
    pub gate: GateSettings,
    /// Train a gate (false: the ablation without one, `--no-gate`; the exported gate is then
    /// always open).
    pub use_gate: bool,
    /// Use anchor samples (false: the ablation without anchor rollouts, `--no-anchors`, in
    /// both stages).
    pub use_anchors: bool,
    /// Seed of stage 1 (initialisation and shuffling); the gate is initialised from
    /// `seed + 1`.
    pub seed: u64,
    /// ONNX Runtime intra-op threads for the encoder and the trunk.
    pub threads: usize,
    /// Most samples per trunk call: the trunk's working memory is set by this, not by the
    /// number of samples (the gradients do not depend on it). 0 sizes it from the policy
    /// ([`auto_rows`]).
    pub trunk_batch: usize,
    /// Continue from the adapter already at `out` (its `lora.safetensors`) and write the next
    /// version, instead of starting fresh at version 1.
    pub resume: bool,
    /// Announce the package to inference over iceoryx2 once it is written.
    pub announce: bool,
    /// iceoryx2 service prefix for the announcement (empty: `flowcorrect/<name>`).
    pub service_prefix: String,
    /// Keep a progress report in this file (JSON, `shm_types::trainer_progress`), replaced as
    /// the training goes and naming the written package at the end; none when unset.
    pub progress: Option<PathBuf>,
    /// Sign the package's manifest with the ed25519 key in this file (64 hexadecimal digits,
    /// readable by its owner only; `trainer keygen` makes one), for an inference process
    /// started with the public half (`--adapter-public-key`); unsigned when unset.
    pub signing_key: Option<PathBuf>,
}

impl Default for FlowCorrectConfig {
    fn default() -> Self {
        Self {
            data: PathBuf::new(),
            base: PathBuf::new(),
            out: PathBuf::new(),
            selection: Selection::default(),
            flow_edit: FlowEditSettings::default(),
            gate: GateSettings::default(),
            use_gate: true,
            use_anchors: true,
            seed: 0,
            threads: 1,
            trunk_batch: 0,
            resume: false,
            announce: false,
            service_prefix: String::new(),
            progress: None,
            signing_key: None,
        }
    }
}

/// Stage 1 settings as configured (`[flow_edit]`); the Euler steps come from the base policy
/// and the anchor weight, when not given, from the sample counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowEditSettings {
    /// LoRA rank r (at least 1).
    pub rank: usize,
    /// LoRA scale s: the edit is `W + s·B·A`.
    pub scale: f64,
    /// Passes over the samples.
    pub epochs: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Samples per Adam step (0: all of them, one step per epoch).
    pub batch_size: usize,
    /// Loss weight of each anchor sample relative to a correction sample. Unset:
    /// [`balanced_anchor_weight`], so that all anchors together weigh [`ANCHOR_SHARE`] of all
    /// corrections, at most 1 each.
    pub anchor_weight: Option<f64>,
}

impl Default for FlowEditSettings {
    fn default() -> Self {
        Self {
            rank: 4,
            scale: 1.0,
            epochs: 200,
            lr: 1e-2,
            batch_size: 0,
            anchor_weight: None,
        }
    }
}

/// Stage 2 settings as configured (`[gate]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateSettings {
    /// Passes over the data (one full-batch Adam step each).
    pub epochs: usize,
    /// Weight λ of the ambiguity penalty α(1 − α).
    pub lambda: f64,
    /// Adam learning rate.
    pub lr: f64,
    /// Gate threshold at run time, written into the adapter package (the edit applies where
    /// α is above it), in (0, 1).
    pub threshold: f32,
    /// Weigh corrected and uncorrected windows equally (corrections are usually the minority).
    pub balance_classes: bool,
}

impl Default for GateSettings {
    fn default() -> Self {
        Self {
            epochs: 300,
            lambda: 0.1,
            lr: 1e-2,
            threshold: 0.5,
            balance_classes: true,
        }
    }
}

/// Why a `trainer correct` configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CorrectConfigError {
    /// The configuration file could not be read.
    #[error("{path}: cannot read the configuration")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not TOML of the configuration's shape (the parser's message names the key).
    #[error("{path}: not a valid `trainer correct` configuration")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// One of the three folders is not set.
    #[error("no `{key}` folder: give --{key} DIR or set `{key}` in the configuration")]
    MissingFolder {
        /// The key: `data`, `base` or `out`.
        key: &'static str,
    },
    /// A value is out of its range.
    #[error("`{key}` = {value} must be {expected}")]
    OutOfRange {
        /// The key, with its section (`flow_edit.lr`).
        key: &'static str,
        /// The value given.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
}

/// The share of the corrections' total weight that all anchor samples together weigh by
/// default (see [`balanced_anchor_weight`]).
///
/// Measured on the pick-and-place policy bundled until 2026-12-21, the corrected cell 3 evaluated on 50 trials
/// of seed 2, adapters trained from four data sets (one `eval-correct` folder, two main-job
/// runs with and without their live anchors): at share 1 (anchors as heavy as corrections)
/// the adapter fixed 24–29 of 50, at 0.2 29–38 (35 on average against 27); the rest of the
/// grid (seed 2, 10 trials a cell) did not move, because the gate, not stage 1's anchors,
/// keeps the edit away from the other cells.
pub const ANCHOR_SHARE: f64 = 0.2;

/// The default weight of one anchor sample relative to a correction sample: all anchors
/// together weigh [`ANCHOR_SHARE`] of all corrections, and an anchor never outweighs a
/// correction (1 when there are no anchors).
pub fn balanced_anchor_weight(corrections: usize, anchors: usize) -> f64 {
    if anchors == 0 {
        1.0
    } else {
        (ANCHOR_SHARE * corrections as f64 / anchors as f64).min(1.0)
    }
}

impl FlowCorrectConfig {
    /// The defaults with these three folders: what `trainer correct --data DATA --base BASE
    /// --out OUT` runs with; change fields as needed.
    pub fn new(data: &Path, base: &Path, out: &Path) -> Self {
        Self {
            data: data.to_owned(),
            base: base.to_owned(),
            out: out.to_owned(),
            ..Self::default()
        }
    }

    /// Parses TOML text (`origin` names it in errors); absent keys take their defaults. The
    /// values are not checked yet (flags may still change them): see [`Self::validate`].
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, CorrectConfigError> {
        toml::from_str(text).map_err(|source| CorrectConfigError::Parse {
            path: origin.to_owned(),
            source,
        })
    }

    /// Reads a configuration file (see [`Self::from_toml`]).
    pub fn load(path: &Path) -> Result<Self, CorrectConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| CorrectConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The configuration as TOML (every key but the unset optional ones); fails only for a
    /// path that is not UTF-8.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Checks that the folders are set and the numbers are in range.
    pub fn validate(&self) -> Result<(), CorrectConfigError> {
        for (key, path) in [
            ("data", &self.data),
            ("base", &self.base),
            ("out", &self.out),
        ] {
            if path.as_os_str().is_empty() {
                return Err(CorrectConfigError::MissingFolder { key });
            }
        }
        let positive = |v: f64| v > 0.0 && v.is_finite();
        let non_negative = |v: f64| v >= 0.0 && v.is_finite();
        let fe = &self.flow_edit;
        let g = &self.gate;
        let checks = [
            ("flow_edit.rank", fe.rank as f64, fe.rank >= 1, "at least 1"),
            ("flow_edit.scale", fe.scale, fe.scale.is_finite(), "finite"),
            (
                "flow_edit.lr",
                fe.lr,
                positive(fe.lr),
                "positive and finite",
            ),
            (
                "flow_edit.anchor_weight",
                fe.anchor_weight.unwrap_or(0.0),
                fe.anchor_weight.is_none_or(non_negative),
                "non-negative and finite",
            ),
            (
                "gate.lambda",
                g.lambda,
                non_negative(g.lambda),
                "non-negative and finite",
            ),
            ("gate.lr", g.lr, positive(g.lr), "positive and finite"),
            (
                "gate.threshold",
                g.threshold as f64,
                g.threshold > 0.0 && g.threshold < 1.0,
                "in (0, 1)",
            ),
        ];
        match checks.into_iter().find(|(_, _, ok, _)| !ok) {
            Some((key, value, _, expected)) => Err(CorrectConfigError::OutOfRange {
                key,
                value,
                expected,
            }),
            None => Ok(()),
        }
    }

    /// Both stages' training settings for a base policy of `ode_steps` Euler steps and
    /// `corrections` correction and `anchors` anchor samples (which balance the anchor weight
    /// when none is configured).
    pub fn training(
        &self,
        ode_steps: usize,
        corrections: usize,
        anchors: usize,
    ) -> AdapterTrainingConfig {
        let fe = &self.flow_edit;
        let flow_edit = FlowEditConfig {
            rank: fe.rank,
            scale: fe.scale,
            ode_steps,
            epochs: fe.epochs,
            batch_size: fe.batch_size,
            adam: AdamConfig::with_lr(fe.lr),
            anchor_weight: fe
                .anchor_weight
                .unwrap_or_else(|| balanced_anchor_weight(corrections, anchors)),
            seed: self.seed,
        };
        let gate = GateConfig {
            lambda: self.gate.lambda,
            epochs: self.gate.epochs,
            adam: AdamConfig::with_lr(self.gate.lr),
            balance_classes: self.gate.balance_classes,
            seed: self.seed + 1,
        };
        AdapterTrainingConfig {
            flow_edit,
            gate,
            use_gate: self.use_gate,
            use_anchors: self.use_anchors,
            gate_threshold: self.gate.threshold,
        }
    }

    /// Samples per trunk call for a policy of these sizes: `trunk_batch`, or sized from the
    /// policy when that is 0.
    pub fn trunk_rows(&self, dims: &PolicyDims) -> usize {
        match self.trunk_batch {
            0 => auto_rows(dims),
            n => n,
        }
    }
}
