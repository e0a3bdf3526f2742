//! The demo's integration tests, one binary: its command line, its errors and its run folder.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod demo_cli;
mod onnx_runtime_errors;
mod run_folder;
