//! FlowCorrect (paper §IV-D, design brief §7): a LoRA flow edit on the policy's head and a
//! gate that decides where to apply it, trained from a few corrections with faer, exported as
//! an adapter package that inference swaps in live.
//!
//! - [`lora`]: the head's weights and the LoRA factors (`W + s·B·A` on both Linear layers),
//! - [`head`]: the head's forward and backward pass with the low-rank terms,
//! - [`adam`]: the optimiser,
//! - [`trunk`]: the frozen trunk (ONNX Runtime) that gives hidden states,
//! - [`flow_edit`]: stage 1, [`gate`]: stage 2, [`train`]: both in order with the ablations,
//! - [`rebase`]: the replay invariant before training, every target measured from the base
//!   ODE's own end point,
//! - [`config`]: the settings of `trainer correct` (TOML, with every default),
//! - [`command`]: `trainer correct` itself, from episodes to the written package,
//! - [`export`]: the adapter package and `lora.safetensors` for continued training,
//! - [`synthetic`]: a known-answer case (random head, synthetic ONNX trunk).

pub mod adam;
pub mod announce;
pub mod base;
pub mod command;
pub mod config;
pub mod encoder;
pub mod export;
pub mod flow_edit;
pub mod gate;
pub mod head;
pub mod lora;
pub mod rebase;
pub mod synthetic;
pub mod train;
pub mod trunk;
