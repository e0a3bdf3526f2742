//! The trainer's integration tests, one binary: configuration files, datasets, base-policy training, FlowCorrect's losses and gradients, `trainer correct`'s settings, export and its parity with ONNX Runtime.

mod config_files;
mod export_package;
mod export_parity;
mod flowcorrect_anchor_weight;
mod flowcorrect_corrections;
mod flowcorrect_end_to_end;
mod flowcorrect_gradients;
mod flowcorrect_synthetic;
mod flowcorrect_trunk_slices;
mod policy_base;
mod policy_dataset;
mod policy_training;
