//! Trainer: base policy training (consistency flow matching), FlowCorrect adapter training (LoRA flow edit and gate), retrain baseline, ONNX export.

pub mod cli;
pub mod dataset;
pub mod export;
pub mod flowcorrect;
pub mod policy;
pub mod replay;
pub mod retrain;
