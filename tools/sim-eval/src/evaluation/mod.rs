//! Closed-loop evaluation on the simulated clock: rollouts of a chunk source (the policy, or
//! the scripted expert) through rt-loop's control core in the world of [`crate::sim_world`],
//! optionally corrected by the scripted teacher through the nudge packet path, recorded in the
//! episode format; and the paper's 6 × 5 grid evaluation.
//!
//! - [`chunk_source`]: the [`ChunkSource`] trait (what the inference process does for the
//!   loop) and the scripted [`ExpertChunkSource`].
//! - [`policy_source`]: [`PolicyChunkSource`] over `inference`'s policy runner.
//! - [`rollout`]: [`run_rollout`], one episode.
//! - [`recording`]: [`recording::record_rollout`], a rollout written to an episode file.
//! - [`grid`]: [`evaluate_grid`], the grid and its table.
//! - [`correction`]: teacher-corrected rollouts and anchors recorded at a failing cell, the
//!   FlowCorrect trainer run on them.

pub mod chunk_source;
pub mod correction;
pub mod grid;
pub mod policy_source;
pub mod recording;
pub mod rollout;

pub use chunk_source::{ChunkSource, ExpertChunkSource};
pub use grid::{CellResult, GridOptions, GridResult, evaluate_cell, evaluate_grid};
pub use policy_source::{PolicyChunkSource, PolicyTaskArgs};
pub use rollout::{RolloutConfig, RolloutResult, run_rollout};
