//! The trainer's integration tests, one binary: configuration files, datasets, base-policy training, FlowCorrect's losses and gradients, `trainer correct`'s settings, export, a writer killed at every step of it, and the export's parity with ONNX Runtime.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod config_files;
mod export_kill_points;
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
