//! Sizes, training settings and the trainer's TOML configuration file.

use serde::{Deserialize, Serialize};
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, MAX_ODE_STEPS, PROPRIO_DIM};
use std::path::{Path, PathBuf};

/// A size or training setting out of range (what [`PolicyConfig::validate`] and
/// [`TrainConfig::validate`] refuse); each message names the keys to fix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// One of the sizes that must be positive is zero.
    #[error("points_per_frame, point_feature_dim, hidden_dim and blocks must be positive")]
    ZeroSize,
    /// The per-point MLP has no widths, or a zero one.
    #[error("point_widths needs at least one positive width")]
    PointWidths,
    /// The proprio MLP does not have exactly two positive widths.
    #[error("proprio_widths needs two positive widths (P → h → out)")]
    ProprioWidths,
    /// The attention heads do not divide the trunk width.
    #[error("heads {heads} must divide hidden_dim {hidden_dim}")]
    Heads {
        /// Configured heads.
        heads: usize,
        /// Configured trunk width d.
        hidden_dim: usize,
    },
    /// The time embedding size is odd or below 2.
    #[error("time_embed_dim must be even and at least 2")]
    TimeEmbedDim,
    /// The MLP expansion factor is zero.
    #[error("mlp_ratio must be positive")]
    MlpRatio,
    /// The Euler step count is outside what a package may record.
    #[error("ode_steps must be in 1..={}", MAX_ODE_STEPS)]
    OdeSteps,
    /// Epochs or batch size are zero.
    #[error("epochs and batch_size must be positive")]
    EpochsOrBatch,
    /// The learning rate is not a positive finite number.
    #[error("learning_rate must be positive")]
    LearningRate,
    /// The consistency fraction or the EMA decay bound is out of its range.
    #[error("consistency_fraction must be in [0, 1] and ema_max_decay in [0, 1)")]
    Fractions,
    /// The point jitter is negative or not finite.
    #[error("point_jitter must be a finite non-negative number")]
    PointJitter,
    /// The proprio jitter is negative or not finite.
    #[error("proprio_jitter must be a finite non-negative number")]
    ProprioJitter,
}

/// Why a trainer configuration file could not be used; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("{path}: cannot read the trainer configuration")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not TOML of the configuration's shape (the parser's message names the key).
    #[error("{path}: not a valid trainer configuration")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// The file parses but a value is out of range.
    #[error("{path}: invalid trainer configuration")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The value refused.
        #[source]
        source: ConfigError,
    },
}

/// Architecture of the policy (design brief §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// Points per frame M after downsampling.
    pub points_per_frame: usize,
    /// Widths of the per-point MLP (each Linear → LayerNorm → ReLU), e.g. `[64, 128]`.
    pub point_widths: Vec<usize>,
    /// Size of the point feature after the final `Linear → LayerNorm`.
    pub point_feature_dim: usize,
    /// Widths of the proprio MLP `P → h → out` (ReLU between), e.g. `[32, 32]`.
    pub proprio_widths: Vec<usize>,
    /// Trunk width d.
    pub hidden_dim: usize,
    /// DiTX blocks.
    pub blocks: usize,
    /// Attention heads (must divide d).
    pub heads: usize,
    /// Sinusoidal time embedding size e (even).
    pub time_embed_dim: usize,
    /// MLP expansion factor of each block.
    pub mlp_ratio: usize,
    /// Default Euler steps N written into the package.
    pub ode_steps: usize,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            points_per_frame: 32,
            point_widths: vec![32, 64],
            point_feature_dim: 32,
            proprio_widths: vec![16, 16],
            hidden_dim: 64,
            blocks: 2,
            heads: 4,
            time_embed_dim: 16,
            mlp_ratio: 4,
            ode_steps: shm_types::dims::DEFAULT_ODE_STEPS,
        }
    }
}

impl PolicyConfig {
    /// Observation frames K.
    pub const OBS_FRAMES: usize = K_OBS;
    /// Prediction horizon H.
    pub const HORIZON: usize = H_PRED;
    /// Action size A.
    pub const ACTION_DIM: usize = ACTION_DIM;
    /// Proprio size P.
    pub const PROPRIO_DIM: usize = PROPRIO_DIM;

    /// Condition token size D_c (point feature + proprio feature).
    pub fn cond_dim(&self) -> usize {
        self.point_feature_dim + self.proprio_widths.last().copied().unwrap_or(0)
    }

    /// Condition tokens T = K · M.
    pub fn cond_tokens(&self) -> usize {
        K_OBS * self.points_per_frame
    }

    /// Checks the sizes for consistency.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.points_per_frame == 0
            || self.point_feature_dim == 0
            || self.hidden_dim == 0
            || self.blocks == 0
        {
            return Err(ConfigError::ZeroSize);
        }
        if self.point_widths.is_empty() || self.point_widths.contains(&0) {
            return Err(ConfigError::PointWidths);
        }
        if self.proprio_widths.len() != 2 || self.proprio_widths.contains(&0) {
            return Err(ConfigError::ProprioWidths);
        }
        if self.heads == 0 || !self.hidden_dim.is_multiple_of(self.heads) {
            return Err(ConfigError::Heads {
                heads: self.heads,
                hidden_dim: self.hidden_dim,
            });
        }
        if self.time_embed_dim < 2 || !self.time_embed_dim.is_multiple_of(2) {
            return Err(ConfigError::TimeEmbedDim);
        }
        if self.mlp_ratio == 0 {
            return Err(ConfigError::MlpRatio);
        }
        if !(1..=MAX_ODE_STEPS).contains(&self.ode_steps) {
            return Err(ConfigError::OdeSteps);
        }
        Ok(())
    }
}

/// Optimisation settings (ManiFlow's recipe, scaled for a CPU).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training windows.
    pub epochs: usize,
    /// Windows per optimiser step.
    pub batch_size: usize,
    /// Peak learning rate of AdamW.
    pub learning_rate: f64,
    /// AdamW β1.
    pub beta1: f64,
    /// AdamW β2.
    pub beta2: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps before the cosine decay.
    pub warmup_steps: usize,
    /// Fraction of each batch trained with the consistency objective (rest: flow matching).
    pub consistency_fraction: f64,
    /// Upper bound of the EMA decay `1 − (1 + step)^−0.75`.
    pub ema_max_decay: f64,
    /// Standard deviation of Gaussian jitter added to normalised points during training.
    pub point_jitter: f64,
    /// Standard deviation of Gaussian jitter added to the normalised proprio inputs (not to
    /// the actions) during training: the policy learns the demonstrated chunk from robot
    /// states a little off the demonstrated path, as the robot's own are when it lags or
    /// overshoots. 0 (the default, as the bundled policies were trained) adds none.
    pub proprio_jitter: f64,
    /// Seed of initialisation, batching and noise.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 600,
            batch_size: 64,
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.95,
            weight_decay: 1e-3,
            warmup_steps: 50,
            consistency_fraction: 0.25,
            ema_max_decay: 0.999,
            point_jitter: 0.01,
            proprio_jitter: 0.0,
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.epochs == 0 || self.batch_size == 0 {
            return Err(ConfigError::EpochsOrBatch);
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(ConfigError::LearningRate);
        }
        if !(0.0..=1.0).contains(&self.consistency_fraction)
            || !(0.0..1.0).contains(&self.ema_max_decay)
        {
            return Err(ConfigError::Fractions);
        }
        if !(self.point_jitter >= 0.0 && self.point_jitter.is_finite()) {
            return Err(ConfigError::PointJitter);
        }
        if !(self.proprio_jitter >= 0.0 && self.proprio_jitter.is_finite()) {
            return Err(ConfigError::ProprioJitter);
        }
        Ok(())
    }
}

/// Where the trainer finds demonstrations and writes packages.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathsConfig {
    /// Demonstrations of task `T` are read from `<demonstrations>/<T>/*.mcap`.
    pub demonstrations: String,
    /// The package of task `T` is written to `<packages>/<T>/base`.
    pub packages: String,
}

impl Default for PathsConfig {
    fn default() -> Self {
        Self {
            demonstrations: "data/demonstrations".into(),
            packages: "data/packages".into(),
        }
    }
}

/// The trainer's configuration file (`trainer/trainer.toml`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainerConfig {
    /// Policy sizes.
    pub policy: PolicyConfig,
    /// Base-policy optimisation.
    pub train: TrainConfig,
    /// Data and output locations.
    pub paths: PathsConfig,
}

impl TrainerConfig {
    /// Reads and validates a configuration file; absent keys take their defaults.
    pub fn load(path: &Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Read {
            path: path.to_owned(),
            source,
        })?;
        let cfg: Self = toml::from_str(&text).map_err(|source| ConfigFileError::Parse {
            path: path.to_owned(),
            source,
        })?;
        cfg.validate().map_err(|source| ConfigFileError::Invalid {
            path: path.to_owned(),
            source,
        })?;
        Ok(cfg)
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.policy.validate()?;
        self.train.validate()
    }
}
