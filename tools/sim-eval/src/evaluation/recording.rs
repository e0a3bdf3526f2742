//! Recorded rollouts: one closed-loop episode written to an episode file with its outcome, as
//! the trainer's correction loader reads them (steps joined to chunks by sequence, the
//! observation history by stamp).

use super::chunk_source::ChunkSource;
use super::rollout::{RolloutConfig, RolloutResult, run_rollout};
use crate::sim_world::{config_hash, sub_seed};
use shm_types::episode::{EpisodeError, EpisodeKind, EpisodeMeta, EpisodeWriter, Outcome};
use std::path::{Path, PathBuf};
use tabletop::teacher::{Teacher, TeacherConfig};

/// Runs one rollout into `path`. With `teacher` the scripted teacher (seeded from the world's
/// seed) corrects it and the episode is a `CorrectedRollout`, otherwise a `Rollout`. `labels`
/// go into the meta (with the placement). Returns the result and the file.
pub fn record_rollout(
    cfg: &RolloutConfig,
    source: &mut dyn ChunkSource,
    teacher: Option<TeacherConfig>,
    path: &Path,
    policy_id: u64,
    adapter_id: u64,
    labels: &[String],
) -> Result<(RolloutResult, PathBuf), EpisodeError> {
    let w = &cfg.world;
    let mut all_labels = vec![format!(
        "placement={:.4},{:.4}",
        w.placement.xy.x, w.placement.xy.y
    )];
    all_labels.extend_from_slice(labels);
    let meta = EpisodeMeta {
        task: w.geometry.kind.name().to_string(),
        seed: w.seed,
        kind: if teacher.is_some() {
            EpisodeKind::CorrectedRollout
        } else {
            EpisodeKind::Rollout
        },
        outcome: None,
        policy_id,
        adapter_id,
        config_hash: config_hash(w),
        labels: all_labels,
    };
    let mut writer = EpisodeWriter::create(path, &meta)?;
    let mut t = teacher.map(|c| Teacher::new(c, sub_seed(w.seed, 9)));
    let result = run_rollout(cfg, source, t.as_mut(), Some(&mut writer))?;
    let outcome = if result.success() {
        Outcome::Success
    } else {
        Outcome::Failure
    };
    let file = writer.finish(outcome)?;
    Ok((result, file))
}
