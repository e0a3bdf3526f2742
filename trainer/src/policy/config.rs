//! Sizes, training settings and the trainer's TOML configuration file.

use serde::{Deserialize, Serialize};
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, PROPRIO_DIM};
use std::path::Path;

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
    pub fn validate(&self) -> Result<(), String> {
        if self.points_per_frame == 0
            || self.point_feature_dim == 0
            || self.hidden_dim == 0
            || self.blocks == 0
        {
            return Err(
                "points_per_frame, point_feature_dim, hidden_dim and blocks must be positive"
                    .into(),
            );
        }
        if self.point_widths.is_empty() || self.point_widths.contains(&0) {
            return Err("point_widths needs at least one positive width".into());
        }
        if self.proprio_widths.len() != 2 || self.proprio_widths.contains(&0) {
            return Err("proprio_widths needs two positive widths (P → h → out)".into());
        }
        if self.heads == 0 || !self.hidden_dim.is_multiple_of(self.heads) {
            return Err(format!(
                "heads {} must divide hidden_dim {}",
                self.heads, self.hidden_dim
            ));
        }
        if self.time_embed_dim < 2 || !self.time_embed_dim.is_multiple_of(2) {
            return Err("time_embed_dim must be even and at least 2".into());
        }
        if self.mlp_ratio == 0 {
            return Err("mlp_ratio must be positive".into());
        }
        if !(1..=shm_types::dims::MAX_ODE_STEPS).contains(&self.ode_steps) {
            return Err(format!(
                "ode_steps must be in 1..={}",
                shm_types::dims::MAX_ODE_STEPS
            ));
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
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), String> {
        if self.epochs == 0 || self.batch_size == 0 {
            return Err("epochs and batch_size must be positive".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err("learning_rate must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.consistency_fraction)
            || !(0.0..1.0).contains(&self.ema_max_decay)
        {
            return Err(
                "consistency_fraction must be in [0, 1] and ema_max_decay in [0, 1)".into(),
            );
        }
        if !(self.point_jitter >= 0.0 && self.point_jitter.is_finite()) {
            return Err("point_jitter must be a finite non-negative number".into());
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
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let cfg: Self =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(cfg)
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), String> {
        self.policy.validate()?;
        self.train.validate()
    }
}
