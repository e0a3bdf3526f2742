//! `trainer correct`: corrections in a data folder + a base policy package → an adapter
//! package (both stages, progress bar, training summary), optionally announced to inference.
//! Continues from the adapter already at `--out` (its `lora.safetensors`) when asked.

use super::base::BasePolicy;
use super::encoder::OrtConditioner;
use super::export::{AdapterContents, lora_from_safetensors, write_adapter};
use super::flow_edit::{EditSample, FlowEditConfig};
use super::gate::GateConfig;
use super::train::{FlowCorrectConfig, TrainedAdapter, train_adapter};
use super::trunk::auto_rows;
use crate::dataset::corrections::{CorrectionSample, CorrectionSet, Selection, load_corrections};
use indicatif::{ProgressBar, ProgressStyle};
use shm_types::episode::ObservationRecord;
use shm_types::trainer_progress::{TrainerProgress, TrainingStage, WrittenAdapter};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The frozen encoder: an observation history → condition tokens `f32[T][D_c]`.
pub trait Conditioner {
    /// Condition tokens for the K frames of one sample, oldest first.
    fn cond(&mut self, observations: &[ObservationRecord]) -> anyhow::Result<Vec<f32>>;
}

/// Options of `trainer correct`.
#[derive(Clone, Debug, clap::Args)]
pub struct CorrectArgs {
    /// Folder of episode files (corrected rollouts and successful rollouts).
    #[arg(long)]
    pub data: PathBuf,
    /// Base policy package folder.
    #[arg(long)]
    pub base: PathBuf,
    /// Adapter package folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Only episodes of these tasks.
    #[arg(long)]
    pub task: Vec<String>,
    /// Only episodes with all of these labels.
    #[arg(long)]
    pub label: Vec<String>,
    /// Only these episodes (file stems).
    #[arg(long)]
    pub episode: Vec<String>,
    /// At most this many anchor samples.
    #[arg(long)]
    pub max_anchors: Option<usize>,
    /// Stage 1 loss weight of each anchor sample relative to a correction sample (default:
    /// balanced, so that all anchors together weigh as much as all corrections, at most 1
    /// each).
    #[arg(long)]
    pub anchor_weight: Option<f64>,
    /// LoRA rank.
    #[arg(long, default_value_t = 4)]
    pub rank: usize,
    /// LoRA scale.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Stage 1 epochs.
    #[arg(long, default_value_t = 200)]
    pub epochs: usize,
    /// Stage 1 learning rate.
    #[arg(long, default_value_t = 1e-2)]
    pub lr: f64,
    /// Stage 2 epochs.
    #[arg(long, default_value_t = 300)]
    pub gate_epochs: usize,
    /// Ambiguity penalty λ.
    #[arg(long, default_value_t = 0.1)]
    pub gate_lambda: f64,
    /// Ablation: no gate (the edit always applies).
    #[arg(long)]
    pub no_gate: bool,
    /// Ablation: no anchor rollouts.
    #[arg(long)]
    pub no_anchors: bool,
    /// Continue from the adapter at `--out` instead of starting fresh.
    #[arg(long)]
    pub resume: bool,
    /// Announce the package to inference when written.
    #[arg(long)]
    pub announce: bool,
    /// iceoryx2 service prefix for the announcement.
    #[arg(long, default_value = "")]
    pub service_prefix: String,
    /// ONNX Runtime threads for the trunk.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Most samples per trunk call: the trunk's working memory is set by this, not by the
    /// number of samples (the gradients do not depend on it). 0 sizes it from the policy
    /// (`trunk::auto_rows`).
    #[arg(long, default_value_t = 0)]
    pub trunk_batch: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keep a progress report in this file (JSON, `shm_types::trainer_progress`), replaced
    /// as the training goes and holding the written package at the end.
    #[arg(long)]
    pub progress: Option<PathBuf>,
}

#[derive(clap::Parser)]
struct CorrectCommandLine {
    #[command(flatten)]
    args: CorrectArgs,
}

impl CorrectArgs {
    /// The options `trainer correct --data DATA --base BASE --out OUT` gives (every other
    /// option at its default), for callers in-process; change fields as needed.
    pub fn new(data: &Path, base: &Path, out: &Path) -> Self {
        use clap::Parser;
        let argv: [&std::ffi::OsStr; 7] = [
            "correct".as_ref(),
            "--data".as_ref(),
            data.as_os_str(),
            "--base".as_ref(),
            base.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        CorrectCommandLine::parse_from(argv).args
    }

    /// The training settings these options ask for, for `corrections` correction and
    /// `anchors` anchor samples.
    pub fn config(
        &self,
        ode_steps: usize,
        corrections: usize,
        anchors: usize,
    ) -> FlowCorrectConfig {
        let mut fe = FlowEditConfig {
            rank: self.rank,
            scale: self.scale,
            epochs: self.epochs,
            ode_steps,
            seed: self.seed,
            anchor_weight: self
                .anchor_weight
                .unwrap_or_else(|| balanced_anchor_weight(corrections, anchors)),
            ..FlowEditConfig::default()
        };
        fe.adam.lr = self.lr;
        let gate = GateConfig {
            epochs: self.gate_epochs,
            lambda: self.gate_lambda,
            seed: self.seed + 1,
            ..GateConfig::default()
        };
        FlowCorrectConfig {
            flow_edit: fe,
            gate,
            use_gate: !self.no_gate,
            use_anchors: !self.no_anchors,
            gate_threshold: 0.5,
        }
    }

    /// The episode selection these options ask for.
    pub fn selection(&self) -> Selection {
        Selection {
            tasks: self.task.clone(),
            labels: self.label.clone(),
            episodes: self.episode.clone(),
            max_anchors: self.max_anchors,
        }
    }
}

/// The anchor weight under which all anchor samples together weigh as much as all correction
/// samples (1 when anchors are fewer: an anchor never outweighs a correction).
pub fn balanced_anchor_weight(corrections: usize, anchors: usize) -> f64 {
    if anchors == 0 {
        1.0
    } else {
        (corrections as f64 / anchors as f64).min(1.0)
    }
}

/// Turns joined samples into normalised, conditioned training samples.
pub fn edit_samples(
    samples: &[CorrectionSample],
    base: &BasePolicy,
    conditioner: &mut dyn Conditioner,
) -> anyhow::Result<Vec<EditSample>> {
    samples
        .iter()
        .map(|s| {
            let cond = conditioner.cond(&s.observations)?;
            Ok(EditSample {
                cond,
                x0: s.x0.iter().flatten().copied().collect(),
                target: s
                    .a_corr
                    .iter()
                    .flat_map(|a| base.actions.normalize(a))
                    .collect(),
                mask: s.mask.clone(),
                anchor: s.anchor,
            })
        })
        .collect()
}

/// What `trainer correct` did.
#[derive(Clone, Debug)]
pub struct CorrectSummary {
    /// The trained adapter.
    pub adapter: TrainedAdapter,
    /// sha256 of the written `adapter.toml`.
    pub sha256: String,
    /// Version written.
    pub version: u32,
    /// Samples used: corrections, anchors, gate-only negatives.
    pub counts: (usize, usize, usize),
    /// Wall time of the training, s.
    pub train_seconds: f64,
}

/// `trainer correct` in-process: loads the base policy package at `args.base`, opens its
/// `encoder.onnx` as the conditioner ([`OrtConditioner`]), trains on the episodes in
/// `args.data` and writes the adapter package to `args.out` (announcing it when asked).
pub fn correct(args: &CorrectArgs) -> anyhow::Result<CorrectSummary> {
    let base = BasePolicy::load(&args.base)?;
    let conditioner = OrtConditioner::new(&base.package, args.threads)?;
    run_correct(args, &base, conditioner)
}

/// Trains and writes the adapter from the episodes in `args.data`, with a caller-supplied
/// base policy and conditioner (the library entry below [`correct`]). The conditioner is
/// dropped once every sample is conditioned, before the trunk is opened, so the encoder's
/// memory is free again while training runs.
pub fn run_correct(
    args: &CorrectArgs,
    base: &BasePolicy,
    mut conditioner: impl Conditioner,
) -> anyhow::Result<CorrectSummary> {
    let mut report = ProgressReport::new(args.progress.clone());
    report.stage(TrainingStage::Loading, 0, 0)?;
    let set: CorrectionSet = load_corrections(&args.data, &args.selection())?;
    for why in &set.skipped {
        eprintln!("skipped: {why}");
    }
    anyhow::ensure!(
        !set.corrections.is_empty(),
        "{}: no corrected chunks in the selected episodes",
        args.data.display()
    );
    let mut samples = edit_samples(&set.corrections, base, &mut conditioner)?;
    samples.extend(edit_samples(&set.anchors, base, &mut conditioner)?);
    let gate_only = edit_samples(&set.uncorrected, base, &mut conditioner)?;
    drop(conditioner);
    let (start, version) = if args.resume {
        let old = policy::package::AdapterPackage::load(&args.out)?;
        anyhow::ensure!(
            old.manifest.base_policy_sha256 == base.package.sha256,
            "{}: adapter was trained for another base policy",
            args.out.display()
        );
        (
            Some(lora_from_safetensors(&old.lora)?),
            old.manifest.version + 1,
        )
    } else {
        (None, 1)
    };
    let cfg = args.config(
        base.package.manifest.ode_steps,
        set.corrections.len(),
        set.anchors.len(),
    );
    let mut trunk = base.trunk(
        args.threads,
        match args.trunk_batch {
            0 => auto_rows(&base.package.manifest.dims),
            n => n,
        },
    )?;
    let gate_epochs = if cfg.use_gate { cfg.gate.epochs } else { 0 };
    report.total_epochs = cfg.flow_edit.epochs + gate_epochs;
    report.stage(TrainingStage::FlowEdit, cfg.flow_edit.epochs, 0)?;
    let bar = ProgressBar::new(report.total_epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let adapter = train_adapter(
        &mut trunk,
        &base.head,
        base.package.manifest.dims.cond_dim,
        &samples,
        &gate_only,
        &cfg,
        start,
        &mut |stage, epoch, loss| {
            bar.set_message(format!("{stage} {loss:.4e}"));
            bar.inc(1);
            let (stage, epochs) = if stage == "gate" {
                (TrainingStage::Gate, gate_epochs)
            } else {
                (TrainingStage::FlowEdit, cfg.flow_edit.epochs)
            };
            report.epoch(stage, epochs, epoch + 1, loss);
        },
    )?;
    bar.finish();
    report.stage(TrainingStage::Writing, 0, 0)?;
    let train_seconds = started.elapsed().as_secs_f64();
    let counts = (
        set.corrections.len(),
        set.anchors.len(),
        set.uncorrected.len(),
    );
    let mut training = toml::Table::new();
    training.insert("corrections".into(), (counts.0 as i64).into());
    training.insert(
        "anchors".into(),
        (if cfg.use_anchors { counts.1 } else { 0 } as i64).into(),
    );
    training.insert("gate_negatives".into(), (counts.2 as i64).into());
    training.insert(
        "flow_edit_epochs".into(),
        (cfg.flow_edit.epochs as i64).into(),
    );
    training.insert(
        "flow_edit_final_loss".into(),
        adapter
            .flow_edit
            .epoch_loss
            .last()
            .copied()
            .unwrap_or(f64::NAN)
            .into(),
    );
    training.insert("anchor_weight".into(), cfg.flow_edit.anchor_weight.into());
    training.insert("gate".into(), cfg.use_gate.into());
    if let Some(g) = &adapter.gate_report {
        training.insert(
            "gate_final_loss".into(),
            g.epoch_loss.last().copied().unwrap_or(f64::NAN).into(),
        );
        training.insert("gate_train_accuracy".into(), g.train_accuracy.into());
    }
    training.insert(
        "trainable_parameters".into(),
        (adapter.parameter_count() as i64).into(),
    );
    training.insert("wall_seconds".into(), train_seconds.into());
    training.insert("continued".into(), args.resume.into());
    training.insert("episodes".into(), episode_stems(&set).into());
    let dims = &base.package.manifest.dims;
    let contents = AdapterContents {
        base_policy_sha256: &base.package.sha256,
        version,
        head: &base.head,
        lora: &adapter.lora,
        gate: &adapter.gate,
        horizon: dims.horizon,
        cond_tokens: dims.cond_tokens,
        gate_threshold: cfg.gate_threshold,
        training,
    };
    let sha256 = write_adapter(&args.out, &contents)?;
    if args.announce {
        let abs = std::fs::canonicalize(&args.out).unwrap_or_else(|_| args.out.clone());
        super::announce::announce_adapter(&args.service_prefix, &abs, version, &sha256)?;
    }
    report.adapter = Some(WrittenAdapter {
        path: std::fs::canonicalize(&args.out).unwrap_or_else(|_| args.out.clone()),
        version,
        sha256: sha256.clone(),
    });
    report.stage(TrainingStage::Done, 0, 0)?;
    Ok(CorrectSummary {
        adapter,
        sha256,
        version,
        counts,
        train_seconds,
    })
}

/// The file stems of the episodes the samples of `set` came from, sorted, each once (the
/// adapter's provenance, kept in its manifest as `training.episodes`).
pub fn episode_stems(set: &CorrectionSet) -> Vec<String> {
    let mut stems: Vec<String> = set
        .corrections
        .iter()
        .chain(&set.anchors)
        .chain(&set.uncorrected)
        .filter_map(|s| s.episode.file_stem())
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    stems.sort();
    stems.dedup();
    stems
}

/// Keeps `--progress FILE` up to date: at every stage change, and after an epoch at most
/// every [`PROGRESS_EVERY`] (an epoch can take milliseconds).
struct ProgressReport {
    path: Option<PathBuf>,
    started: Instant,
    last_write: Option<Instant>,
    total_epochs: usize,
    done_epochs: usize,
    epochs_started_s: Option<f64>,
    now: Option<TrainerProgress>,
    adapter: Option<WrittenAdapter>,
}

/// Shortest time between two progress writes within a stage.
const PROGRESS_EVERY: std::time::Duration = std::time::Duration::from_millis(250);

impl ProgressReport {
    fn new(path: Option<PathBuf>) -> Self {
        Self {
            path,
            started: Instant::now(),
            last_write: None,
            total_epochs: 0,
            done_epochs: 0,
            epochs_started_s: None,
            now: None,
            adapter: None,
        }
    }

    fn snapshot(
        &self,
        stage: TrainingStage,
        epochs: usize,
        epoch: usize,
        loss: Option<f64>,
    ) -> TrainerProgress {
        TrainerProgress {
            stage,
            epoch,
            epochs,
            done_epochs: self.done_epochs,
            total_epochs: self.total_epochs,
            elapsed_s: self.started.elapsed().as_secs_f64(),
            epochs_started_s: self.epochs_started_s,
            loss: loss.filter(|l| l.is_finite()),
            adapter: self.adapter.clone(),
        }
    }

    /// A new stage: written at once (an error to write it is the trainer's error).
    fn stage(&mut self, stage: TrainingStage, epochs: usize, epoch: usize) -> anyhow::Result<()> {
        if stage == TrainingStage::FlowEdit {
            self.epochs_started_s = Some(self.started.elapsed().as_secs_f64());
        }
        let p = self.snapshot(stage, epochs, epoch, None);
        self.now = Some(p);
        self.flush()
    }

    /// An epoch finished; written when the last write is old enough. A failed write here
    /// is said once and leaves the training running.
    fn epoch(&mut self, stage: TrainingStage, epochs: usize, epoch: usize, loss: f64) {
        self.done_epochs += 1;
        let p = self.snapshot(stage, epochs, epoch, Some(loss));
        self.now = Some(p);
        let due = self
            .last_write
            .is_none_or(|t| t.elapsed() >= PROGRESS_EVERY)
            || epoch == epochs;
        if due && let Err(e) = self.flush() {
            eprintln!("trainer: {e:#}");
            self.path = None;
        }
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        let (Some(path), Some(p)) = (&self.path, &self.now) else {
            return Ok(());
        };
        p.write(path)
            .map_err(|e| anyhow::anyhow!("{}: writing the progress report: {e}", path.display()))?;
        self.last_write = Some(Instant::now());
        Ok(())
    }
}
