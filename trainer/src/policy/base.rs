//! `trainer base`: demonstrations of a task → windows → normalisation → training → package.

use super::{PolicyConfig, PolicyModel, PolicyTrainer, Progress, TrainConfig, TrainingSummary};
use crate::dataset::demonstrations::{load_demonstrations, windows_of_all};
use crate::dataset::{Normalization, TrainingSet};
use crate::export::{load_policy_model, write_policy_package};
use std::path::{Path, PathBuf};

/// What a base-policy run produced.
#[derive(Clone, Debug)]
pub struct BaseResult {
    /// The package folder.
    pub package: PathBuf,
    /// sha256 of its `policy.toml`.
    pub sha256: String,
    /// Demonstrations used.
    pub demonstrations: usize,
    /// Training summary.
    pub summary: TrainingSummary,
}

/// Trains a base policy for `task` from the demonstrations in `demos` and writes its package to
/// `out`.
///
/// With `init`, training continues from that package's weights and normalisation (a warm
/// restart: a fresh optimiser and learning-rate schedule, `train.epochs` more epochs) instead
/// of a random initialisation; the package must be of `task` and of the sizes in `policy`, and
/// the new manifest records it (`init_sha256`, `init_epochs`).
pub fn train_base(
    task: &str,
    demos: &Path,
    out: &Path,
    policy: &PolicyConfig,
    train: &TrainConfig,
    init: Option<&Path>,
    progress: &mut dyn FnMut(&Progress),
) -> anyhow::Result<BaseResult> {
    let episodes = load_demonstrations(demos)?;
    if let Some(e) = episodes.iter().find(|e| e.meta.task != task) {
        anyhow::bail!(
            "{}: episode of task {:?}, expected {task:?}",
            e.path.display(),
            e.meta.task
        );
    }
    let samples = windows_of_all(&episodes, policy.points_per_frame);
    let (model, norm, lineage) = match init {
        None => {
            let norm = Normalization::fit(&samples).ok_or_else(|| {
                anyhow::anyhow!("{}: demonstrations hold no finite data", demos.display())
            })?;
            (PolicyModel::new(policy, train.seed)?, norm, None)
        }
        Some(dir) => {
            let (model, norm, pkg) = load_policy_model(dir)?;
            if pkg.manifest.name != task {
                anyhow::bail!(
                    "{}: a policy of task {:?}, cannot continue it for {task:?}",
                    dir.display(),
                    pkg.manifest.name
                );
            }
            if model.config != *policy {
                anyhow::bail!(
                    "{}: its architecture differs from the configured [policy] sizes",
                    dir.display()
                );
            }
            let count = |k: &str| pkg.manifest.training.get(k).and_then(|v| v.as_integer());
            let before = count("epochs").unwrap_or(0) + count("init_epochs").unwrap_or(0);
            (model, norm, Some((pkg.sha256, before)))
        }
    };
    let set = TrainingSet::from_samples(&samples, &norm, policy.points_per_frame)?;
    let mut trainer = PolicyTrainer::new(model, train)?;
    let summary = trainer.train(&set, progress)?;
    let mut t = summary_table(&summary, train);
    if let Some((sha, before)) = lineage {
        t.insert("init_sha256".into(), sha.into());
        t.insert("init_epochs".into(), toml::Value::Integer(before));
    }
    t.insert("task".into(), task.into());
    t.insert(
        "demonstrations".into(),
        toml::Value::Integer(episodes.len() as i64),
    );
    let sha = write_policy_package(out, task, &trainer.ema, &norm, t)?;
    Ok(BaseResult {
        package: out.to_path_buf(),
        sha256: sha,
        demonstrations: episodes.len(),
        summary,
    })
}

/// The training summary as the manifest's training table.
pub fn summary_table(s: &TrainingSummary, train: &TrainConfig) -> toml::Table {
    let mut t = toml::Table::new();
    t.insert(
        "objective".into(),
        "flow matching + consistency (ManiFlow), EMA weights".into(),
    );
    t.insert("samples".into(), toml::Value::Integer(s.samples as i64));
    t.insert("epochs".into(), toml::Value::Integer(s.epochs as i64));
    t.insert("steps".into(), toml::Value::Integer(s.steps as i64));
    t.insert(
        "first_epoch_loss".into(),
        toml::Value::Float(s.first_epoch_loss as f64),
    );
    t.insert(
        "last_epoch_loss".into(),
        toml::Value::Float(s.last_epoch_loss as f64),
    );
    t.insert("wall_s".into(), toml::Value::Float(s.wall_s));
    if let Ok(v) = toml::Value::try_from(train) {
        t.insert("config".into(), v);
    }
    t
}
