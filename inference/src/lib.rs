//! The inference process: policy packages (crate `policy`) served in ONNX Runtime, with the
//! base head, the LoRA-merged head and the gate; adapters swapped live.
//!
//! - [`loader`]: validating adapter packages off the serving thread.
//! - [`observation`], [`server`], [`seam`], [`recorder`], [`status`]: the serving core
//!   ([`seam`]: which rows of a new chunk the chunk before it guides).
//! - [`ipc`], [`app`]: the iceoryx2 edge and the process loop.
//! - `peer` (feature `testing`): the other side of the process's ports, for tests and
//!   benchmarks.

pub mod app;
pub mod ipc;
pub mod loader;
pub mod observation;
#[cfg(feature = "testing")]
pub mod peer;
pub mod recorder;
pub mod seam;
pub mod server;
pub mod status;
