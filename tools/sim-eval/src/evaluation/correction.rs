//! The FlowCorrect loop in simulation (the paper's correction experiment): at a cell the base policy fails,
//! the scripted teacher corrects rollouts through the nudge path; those and anchors
//! (successful uncorrected rollouts elsewhere on the grid) are recorded; the trainer's
//! FlowCorrect library trains an adapter package on them; the adapter is then evaluated.

use super::grid::{trial_seed, trial_world};
use super::policy_source::PolicyChunkSource;
use super::recording::record_rollout;
use super::rollout::{RolloutConfig, RolloutResult};
use anyhow::Context;
use policy::downsample::farthest_point_sample;
use policy::runner::{Observation, PolicyRunner};
use shm_types::dims::POINT_CAPACITY;
use shm_types::episode::ObservationRecord;
use std::path::{Path, PathBuf};
use tabletop::task::{Placement, TaskGeometry, grid_placements};
use tabletop::teacher::TeacherConfig;
use trainer::flowcorrect::base::BasePolicy;
use trainer::flowcorrect::command::{Conditioner, CorrectSummary, run_correct};
use trainer::flowcorrect::config::FlowCorrectConfig;

/// The frozen encoder of a policy runner as the trainer's conditioner: each frame's recorded
/// cloud downsampled by the inference process's farthest-point sampling, then the encoder.
pub struct RunnerConditioner<'a> {
    runner: &'a mut PolicyRunner,
    obs: Observation,
    dist: Vec<f32>,
}

impl<'a> RunnerConditioner<'a> {
    /// A conditioner over `runner`'s encoder.
    pub fn new(runner: &'a mut PolicyRunner) -> Self {
        let m = runner.dims().points_per_frame;
        Self {
            runner,
            obs: Observation::zeros(m),
            dist: vec![0.0; POINT_CAPACITY],
        }
    }
}

impl Conditioner for RunnerConditioner<'_> {
    fn cond(&mut self, observations: &[ObservationRecord]) -> anyhow::Result<Vec<f32>> {
        let k = self.obs.proprio.len();
        anyhow::ensure!(
            observations.len() == k,
            "{} observation frames, the policy needs {k}",
            observations.len()
        );
        let m = self.obs.points.len() / k;
        for (i, o) in observations.iter().enumerate() {
            anyhow::ensure!(!o.points.is_empty(), "observation frame {i} has no points");
            if self.dist.len() < o.points.len() {
                self.dist.resize(o.points.len(), 0.0);
            }
            farthest_point_sample(
                &o.points,
                &mut self.obs.points[i * m..(i + 1) * m],
                &mut self.dist,
            );
            self.obs.proprio[i] = o.proprio;
            self.obs.stamps_ns[i] = o.stamp_ns;
        }
        Ok(self.runner.encode(&self.obs)?.to_vec())
    }
}

/// What was recorded for training.
#[derive(Clone, Debug, Default)]
pub struct Collected {
    /// Teacher-corrected rollouts at the failing cell.
    pub corrected: Vec<(RolloutResult, PathBuf)>,
    /// Successful uncorrected rollouts at other cells.
    pub anchors: Vec<(RolloutResult, PathBuf)>,
}

/// Records `corrections` teacher-corrected rollouts at `cell` and up to `anchors` successful
/// uncorrected rollouts at the other cells (in grid order, one try per cell and round) into
/// `dir`. Seeds are disjoint from the evaluation's trial seeds.
#[allow(clippy::too_many_arguments)] // the experiment's settings, each named at the call
pub fn collect(
    geometry: TaskGeometry,
    cell: usize,
    corrections: usize,
    anchors: usize,
    seed: u64,
    teacher: TeacherConfig,
    source: &mut PolicyChunkSource,
    dir: &Path,
) -> anyhow::Result<Collected> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let cells: Vec<Placement> = grid_placements();
    let id = source.runner().policy_id();
    let mut out = Collected::default();
    for k in 0..corrections {
        let w = trial_world(geometry, cells[cell], trial_seed(seed, cell, 500 + k));
        let path = dir.join(format!("corrected-{cell:02}-{k:02}.mcap"));
        let labels = [format!("cell={cell}")];
        let r = record_rollout(
            &RolloutConfig::new(w),
            source,
            Some(teacher),
            &path,
            id,
            0,
            &labels,
        )?;
        out.corrected.push(r);
    }
    out.anchors = collect_anchors(geometry, &[cell], anchors, seed, source, dir)?;
    Ok(out)
}

/// Records up to `count` successful uncorrected rollouts of `source`'s policy (anchors) at
/// the grid cells other than `exclude`, in grid order, one try per cell and round for three
/// rounds, into `dir` as `anchor-<cell>-<round>.mcap` (failed tries are not kept). Seeds are
/// disjoint from the evaluation's trial seeds.
pub fn collect_anchors(
    geometry: TaskGeometry,
    exclude: &[usize],
    count: usize,
    seed: u64,
    source: &mut PolicyChunkSource,
    dir: &Path,
) -> anyhow::Result<Vec<(RolloutResult, PathBuf)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let id = source.runner().policy_id();
    let mut out = Vec::new();
    'rounds: for round in 0..3 {
        for (i, p) in grid_placements().iter().enumerate() {
            if out.len() >= count {
                break 'rounds;
            }
            if exclude.contains(&i) {
                continue;
            }
            let w = trial_world(geometry, *p, trial_seed(seed, i, 600 + round));
            let path = dir.join(format!("anchor-{i:02}-{round}.mcap"));
            let labels = [format!("cell={i}")];
            let (r, file) =
                record_rollout(&RolloutConfig::new(w), source, None, &path, id, 0, &labels)?;
            if r.success() {
                out.push((r, file));
            } else {
                std::fs::remove_file(&file)
                    .with_context(|| format!("removing {}", file.display()))?;
            }
        }
    }
    Ok(out)
}

/// The trainer's `correct` settings with their defaults for these folders (what `trainer
/// correct --data DATA --base BASE --out OUT` runs with). It cannot fail; the `Result` keeps
/// the callers that `?` it unchanged.
pub fn correct_args(data: &Path, base: &Path, out: &Path) -> anyhow::Result<FlowCorrectConfig> {
    Ok(FlowCorrectConfig::new(data, base, out))
}

/// Trains an adapter package at `cfg.out` from the episodes in `cfg.data` with the base
/// package at `cfg.base`, the encoder of `runner` conditioning the samples.
pub fn train(cfg: &FlowCorrectConfig, runner: &mut PolicyRunner) -> anyhow::Result<CorrectSummary> {
    let base = BasePolicy::load(&cfg.base)
        .with_context(|| format!("loading base policy {}", cfg.base.display()))?;
    run_correct(cfg, &base, RunnerConditioner::new(runner))
}
