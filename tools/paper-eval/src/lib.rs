//! The paper's whole evaluation (FlowCorrect §V) on the simulated clock, by one command
//! (`eval-paper`): per task, the base policy on the 30 ID cells, three ID-hard cells and one
//! OOD-hard condition chosen on a selection seed, the scripted teacher's corrected rollouts
//! and anchor rollouts, FlowCorrect and retraining with their ablations trained by the
//! trainer, and every policy evaluated again. Rollouts run rt-loop's control core and nudge
//! filter and the inference process's serving core on ONNX Runtime, as `eval-grid` does.
//!
//! - [`protocol`]: the variants, conditions and seeds (data only).
//! - [`cache`]: stages cached on disk, so a killed run resumes.
//! - [`trials`]: rollouts spread over worker threads.
//! - [`train`]: the trainer run in a process of its own, timed and measured.
//! - [`pipeline`]: one task through every stage.
//! - [`report`], [`figures`], [`reference`]: the tables and pictures beside the paper's.

pub mod cache;
pub mod figures;
pub mod pipeline;
pub mod protocol;
pub mod reference;
pub mod report;
pub mod train;
pub mod trials;
