//! The base policy (design brief §6) in candle: DP3-style pointwise encoder, DiTX trunk, MLP
//! head, consistency flow matching training with AdamW and EMA.

pub mod base;
pub mod config;
pub mod encoder;
pub mod flops;
pub mod head;
pub mod layers;
pub mod model;
pub mod train;
pub mod trunk;

pub use config::{PolicyConfig, TrainConfig, TrainerConfig};
pub use model::PolicyModel;
pub use train::{EpochLog, PolicyTrainer, Progress, TrainingSummary};
