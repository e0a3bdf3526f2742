//! The policy crate's integration tests, one binary: packages, adapter validation, graphs against reference arithmetic, the fusion pass, the runner in ONNX Runtime.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod adapter_validation;
mod fusion;
mod graphs_match_reference;
mod onnx_runtime_round_trip;
mod runner;
