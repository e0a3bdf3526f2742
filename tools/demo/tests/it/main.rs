//! The demo's integration tests, one binary: its command line and its errors.

mod demo_cli;
mod onnx_runtime_errors;
