//! Policy and adapter packages and the code that runs them, shared by the inference process,
//! the trainer and the evaluation (none of it serves or trains):
//!
//! - [`package`]: the package formats (manifests, normalisation, weights), reading with every
//!   error naming its file, and atomic writing.
//! - [`onnx_graph`], [`graphs`]: building ONNX graphs (the LoRA-merged head, the gate).
//! - [`runtime`]: finding and loading ONNX Runtime's shared library.
//! - [`bound_session`], [`runner`]: the in-process runner (encoder, trunk, heads, gate, the
//!   N-step ODE); [`trunk_split`]: the trunk split into the part run once per chunk (the
//!   condition's keys and values) and the part run at every step.
//! - [`seam_guide`]: a new chunk's rows pinned towards the chunk it follows while it is
//!   sampled, so that consecutive chunks agree where they meet.
//! - [`adapter_check`]: validating an adapter package before it may serve.
//! - [`signing`]: ed25519 signatures over adapter manifests (trainer signs, inference checks).
//! - [`downsample`]: farthest-point sampling of a point cloud to the policy's M points.
//! - `fixture` (feature `testing`): packages from random weights with the policy's ONNX
//!   contract, for tests and benchmarks.

pub mod adapter_check;
pub mod bound_session;
pub mod downsample;
#[cfg(feature = "testing")]
pub mod fixture;
pub mod fusion;
pub mod graphs;
pub mod kill_point;
pub mod onnx_graph;
pub mod package;
pub mod runner;
pub mod runtime;
pub mod seam_guide;
pub mod signing;
mod trunk_sessions;
pub mod trunk_split;

pub use runner::{Adapter, ChunkMatrix, GateMode, GraphForm, Observation, PolicyRunner, Sample};
