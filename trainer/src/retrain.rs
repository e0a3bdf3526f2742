//! The retrain baseline (the paper's RT): fine-tune the whole base policy (encoder, trunk,
//! head) with its own training objective on the same corrections and anchors FlowCorrect
//! uses — corrected chunks with their a_corr as the action targets, anchors with a_base.

use crate::dataset::corrections::{CorrectionSample, CorrectionSet, Selection, load_corrections};
use crate::dataset::{Frame, Normalization, RawSample, TrainingSet};
use crate::export::package::{load_policy_model, write_policy_package};
use crate::policy::config::TrainConfig;
use crate::policy::train::{PolicyTrainer, Progress, TrainingSummary};
use std::path::{Path, PathBuf};

/// A correction sample as a base-policy training window (actions = its a_corr).
pub fn raw_sample(s: &CorrectionSample) -> RawSample {
    RawSample {
        frames: s
            .observations
            .iter()
            .map(|o| Frame {
                points: o.points.clone(),
                proprio: o.proprio,
            })
            .collect(),
        actions: s.a_corr.clone(),
    }
}

/// The windows RT trains on: every correction, plus the anchors when `anchors`.
pub fn retrain_samples(set: &CorrectionSet, anchors: bool) -> Vec<RawSample> {
    let extra: &[CorrectionSample] = if anchors { &set.anchors } else { &[] };
    set.corrections
        .iter()
        .chain(extra)
        .map(raw_sample)
        .collect()
}

/// Fine-tunes the policy package at `base` on `samples` and returns the trainer (model and EMA)
/// and its summary. The normalisation of the base policy is kept.
pub fn retrain(
    base: &Path,
    samples: &[RawSample],
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(&Progress),
) -> anyhow::Result<(PolicyTrainer, Normalization, TrainingSummary)> {
    anyhow::ensure!(!samples.is_empty(), "no samples to retrain on");
    let (model, norm, _pkg) = load_policy_model(base)?;
    let m = model.config.points_per_frame;
    let set = TrainingSet::from_samples(samples, &norm, m)?;
    let mut trainer = PolicyTrainer::new(model, cfg)?;
    let summary = trainer.train(&set, progress)?;
    Ok((trainer, norm, summary))
}

/// Default epochs of `trainer retrain` (`--epochs`).
pub const DEFAULT_RETRAIN_EPOCHS: usize = 50;
/// Default peak learning rate of `trainer retrain` (`--lr`).
pub const DEFAULT_RETRAIN_LR: f64 = 3e-4;

/// Options of `trainer retrain`.
#[derive(Clone, Debug, clap::Args)]
pub struct RetrainArgs {
    /// Folder of episode files (corrected rollouts and successful rollouts).
    #[arg(long)]
    pub data: PathBuf,
    /// Base policy package folder.
    #[arg(long)]
    pub base: PathBuf,
    /// Policy package folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Only episodes of these tasks.
    #[arg(long)]
    pub task: Vec<String>,
    /// At most this many anchor samples.
    #[arg(long)]
    pub max_anchors: Option<usize>,
    /// Ablation: no anchor rollouts (corrections only).
    #[arg(long)]
    pub no_anchors: bool,
    /// Passes over the correction (and anchor) windows.
    #[arg(long, default_value_t = DEFAULT_RETRAIN_EPOCHS)]
    pub epochs: usize,
    /// Peak learning rate of AdamW (no warm-up, cosine decay).
    #[arg(long, default_value_t = DEFAULT_RETRAIN_LR)]
    pub lr: f64,
    /// Seed of batching and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl RetrainArgs {
    /// The optimisation settings these options ask for (the base recipe otherwise).
    pub fn train_config(&self) -> TrainConfig {
        TrainConfig {
            epochs: self.epochs,
            learning_rate: self.lr,
            warmup_steps: 0,
            seed: self.seed,
            ..TrainConfig::default()
        }
    }
}

/// What `trainer retrain` did.
#[derive(Clone, Debug)]
pub struct RetrainResult {
    /// sha256 of the written `policy.toml`.
    pub sha256: String,
    /// The training run.
    pub summary: TrainingSummary,
    /// Trainable parameters (the whole policy).
    pub parameters: usize,
}

/// `trainer retrain`: loads the corrections in `args.data` and writes the fine-tuned policy.
pub fn run_retrain(
    args: &RetrainArgs,
    progress: &mut dyn FnMut(&Progress),
) -> anyhow::Result<RetrainResult> {
    let selection = Selection {
        tasks: args.task.clone(),
        max_anchors: args.max_anchors,
        ..Selection::default()
    };
    let set = load_corrections(&args.data, &selection)?;
    for why in &set.skipped {
        eprintln!("skipped: {why}");
    }
    anyhow::ensure!(
        !set.corrections.is_empty(),
        "{}: no corrected chunks in the selected episodes",
        args.data.display()
    );
    let samples = retrain_samples(&set, !args.no_anchors);
    let name = policy::package::PolicyPackage::load(&args.base)?
        .manifest
        .name;
    let (trainer, norm, summary) = retrain(&args.base, &samples, &args.train_config(), progress)?;
    let mut training = crate::policy::base::summary_table(&summary, &args.train_config());
    training.insert(
        "retrained_from".into(),
        args.base.display().to_string().into(),
    );
    training.insert("corrections".into(), (set.corrections.len() as i64).into());
    training.insert(
        "anchors".into(),
        (if args.no_anchors {
            0
        } else {
            set.anchors.len()
        } as i64)
            .into(),
    );
    let sha256 = write_policy_package(&args.out, &name, &trainer.ema, &norm, training)?;
    Ok(RetrainResult {
        sha256,
        summary,
        parameters: trainer.model.parameter_count(),
    })
}
