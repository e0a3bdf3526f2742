//! `trainer correct`: corrections in a data folder + a base policy package → an adapter
//! package (both stages, progress bar, training summary), optionally announced to inference.
//! Continues from the adapter already at the output folder (its `lora.safetensors`) when
//! asked. The settings are a [`FlowCorrectConfig`].

use super::base::BasePolicy;
use super::config::FlowCorrectConfig;
use super::encoder::OrtConditioner;
use super::export::{AdapterContents, lora_from_safetensors, write_adapter};
use super::flow_edit::EditSample;
use super::gate::Gate;
use super::lora::Lora;
use super::rebase::{REPLAY_TOLERANCE, rebase_on_end_points};
use super::train::{AdapterTrainingConfig, TrainedAdapter, train_adapter};
use super::trunk::Trunk;
use crate::dataset::corrections::{CorrectionSample, CorrectionSet, load_corrections};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use shm_types::episode::ObservationRecord;
use shm_types::trainer_progress::{TrainerProgress, TrainingStage, WrittenAdapter};
use std::path::PathBuf;
use std::time::Instant;

/// The frozen encoder: an observation history → condition tokens `f32[T][D_c]`.
pub trait Conditioner {
    /// Condition tokens for the K frames of one sample, oldest first.
    fn cond(&mut self, observations: &[ObservationRecord]) -> anyhow::Result<Vec<f32>>;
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
                guide: s.guide.iter().flatten().copied().collect(),
                guide_weights: s.guide_weights.clone(),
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

/// `trainer correct` in-process: checks `cfg`, loads the base policy package at `cfg.base`,
/// opens its `encoder.onnx` as the conditioner ([`OrtConditioner`]), trains on the episodes in
/// `cfg.data` and writes the adapter package to `cfg.out` (announcing it when asked).
pub fn correct(cfg: &FlowCorrectConfig) -> anyhow::Result<CorrectSummary> {
    cfg.validate()?;
    let base = BasePolicy::load(&cfg.base)?;
    let conditioner = OrtConditioner::new(&base.package, cfg.threads)?;
    run_correct(cfg, &base, conditioner)
}

/// Trains and writes the adapter from the episodes in `cfg.data`, with a caller-supplied
/// base policy and conditioner (the library entry below [`correct`]). The conditioner is
/// dropped once every sample is conditioned, before the trunk is opened, so the encoder's
/// memory is free again while training runs.
pub fn run_correct(
    cfg: &FlowCorrectConfig,
    base: &BasePolicy,
    conditioner: impl Conditioner,
) -> anyhow::Result<CorrectSummary> {
    cfg.validate()?;
    let mut report = ProgressReport::new(cfg.progress.clone());
    report.stage(TrainingStage::Loading, 0, 0)?;
    let set = load_set(cfg)?;
    let (samples, gate_only) = condition(&set, base, conditioner)?;
    let (start, version) = starting_point(cfg, base)?;
    let mut trunk = base.trunk(cfg.threads, cfg.trunk_rows(&base.package.manifest.dims))?;
    let (samples, gate_only) = rebase(&mut trunk, base, &set, samples, gate_only, &cfg.data)?;
    let corrections = samples.iter().filter(|s| !s.anchor).count();
    let anchors = samples.len() - corrections;
    let training = cfg.training(base.package.manifest.ode_steps, corrections, anchors);
    let (adapter, train_seconds) = train_with_progress(
        &mut trunk,
        base,
        (&samples, &gate_only),
        &training,
        start,
        &mut report,
    )?;
    let counts = (corrections, anchors, gate_only.len());
    let table = training_table(&training, &adapter, counts, train_seconds, cfg.resume, &set);
    let sha256 = write_package(cfg, base, &adapter, version, &training, table, &mut report)?;
    Ok(CorrectSummary {
        adapter,
        sha256,
        version,
        counts,
        train_seconds,
    })
}

/// The selected episodes of `cfg.data` joined into samples (what was skipped is printed);
/// refused when no chunk was corrected.
fn load_set(cfg: &FlowCorrectConfig) -> anyhow::Result<CorrectionSet> {
    let set = load_corrections(&cfg.data, &cfg.selection)?;
    for why in &set.skipped {
        eprintln!("skipped: {why}");
    }
    anyhow::ensure!(
        !set.corrections.is_empty(),
        "{}: no corrected chunks in the selected episodes",
        cfg.data.display()
    );
    Ok(set)
}

/// The replay invariant and the end-point targets ([`rebase_on_end_points`]) for the samples
/// of both stages; what was refused is printed, and the training is refused when no corrected
/// chunk is left.
fn rebase(
    trunk: &mut dyn Trunk,
    base: &BasePolicy,
    set: &CorrectionSet,
    samples: Vec<EditSample>,
    gate_only: Vec<EditSample>,
    data: &std::path::Path,
) -> anyhow::Result<(Vec<EditSample>, Vec<EditSample>)> {
    let joined: Vec<&CorrectionSample> = set.corrections.iter().chain(&set.anchors).collect();
    let (samples, a) = rebase_on_end_points(trunk, base, &joined, samples, REPLAY_TOLERANCE)?;
    let joined: Vec<&CorrectionSample> = set.uncorrected.iter().collect();
    let (gate_only, b) = rebase_on_end_points(trunk, base, &joined, gate_only, REPLAY_TOLERANCE)?;
    for why in a.refused.iter().chain(&b.refused) {
        eprintln!("refused: {why}");
    }
    let (worst, at) = if b.worst > a.worst {
        (b.worst, &b.worst_at)
    } else {
        (a.worst, &a.worst_at)
    };
    eprintln!(
        "replay: {} chunks re-run from their x0 reproduce the logged actions within {worst:.1e} \
         ({at}); targets moved onto the base end point by at most {:.1e}; {} adapted chunks \
         kept as logged",
        a.checked + b.checked,
        a.largest_shift.max(b.largest_shift),
        a.adapted + b.adapted
    );
    anyhow::ensure!(
        samples.iter().any(|s| !s.anchor),
        "{}: no corrected chunk left after the replay check",
        data.display()
    );
    Ok((samples, gate_only))
}

/// The training samples of `set`, conditioned by `conditioner` (dropped at the end): the
/// corrections and anchors for both stages, then the uncorrected windows of corrected
/// rollouts (gate negatives only).
fn condition(
    set: &CorrectionSet,
    base: &BasePolicy,
    mut conditioner: impl Conditioner,
) -> anyhow::Result<(Vec<EditSample>, Vec<EditSample>)> {
    let mut samples = edit_samples(&set.corrections, base, &mut conditioner)?;
    samples.extend(edit_samples(&set.anchors, base, &mut conditioner)?);
    let gate_only = edit_samples(&set.uncorrected, base, &mut conditioner)?;
    Ok((samples, gate_only))
}

/// Where training starts and the version it writes: fresh at version 1, or, when resuming,
/// from the factors of the adapter at `cfg.out` (which must have been trained for this base
/// policy) at its version plus one.
fn starting_point(
    cfg: &FlowCorrectConfig,
    base: &BasePolicy,
) -> anyhow::Result<(Option<(Lora, Gate)>, u32)> {
    if !cfg.resume {
        return Ok((None, 1));
    }
    let old = policy::package::AdapterPackage::load(&cfg.out)?;
    anyhow::ensure!(
        old.manifest.base_policy_sha256 == base.package.sha256,
        "{}: adapter was trained for another base policy",
        cfg.out.display()
    );
    let start = lora_from_safetensors(&old.lora)
        .with_context(|| format!("{}: continuing from its LoRA factors", cfg.out.display()))?;
    Ok((Some(start), old.manifest.version + 1))
}

/// Runs both stages on `(samples, gate_only)` with a progress bar and the progress report;
/// returns the adapter and the training's wall time, s.
fn train_with_progress(
    trunk: &mut dyn Trunk,
    base: &BasePolicy,
    (samples, gate_only): (&[EditSample], &[EditSample]),
    training: &AdapterTrainingConfig,
    start: Option<(Lora, Gate)>,
    report: &mut ProgressReport,
) -> anyhow::Result<(TrainedAdapter, f64)> {
    let flow_edit_epochs = training.flow_edit.epochs;
    let gate_epochs = if training.use_gate {
        training.gate.epochs
    } else {
        0
    };
    report.total_epochs = flow_edit_epochs + gate_epochs;
    report.stage(TrainingStage::FlowEdit, flow_edit_epochs, 0)?;
    let bar = ProgressBar::new(report.total_epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let adapter = train_adapter(
        trunk,
        &base.head,
        base.package.manifest.dims.cond_dim,
        samples,
        gate_only,
        training,
        start,
        &mut |stage, epoch, loss| {
            bar.set_message(format!("{stage} {loss:.4e}"));
            bar.inc(1);
            let (stage, epochs) = if stage == "gate" {
                (TrainingStage::Gate, gate_epochs)
            } else {
                (TrainingStage::FlowEdit, flow_edit_epochs)
            };
            report.epoch(stage, epochs, epoch + 1, loss);
        },
    )?;
    bar.finish();
    report.stage(TrainingStage::Writing, 0, 0)?;
    Ok((adapter, started.elapsed().as_secs_f64()))
}

/// The adapter manifest's `training` table: sample counts (corrections, anchors, gate
/// negatives), both stages' settings and final losses, the wall time, whether it continued an
/// adapter, and the episodes it came from.
fn training_table(
    training: &AdapterTrainingConfig,
    adapter: &TrainedAdapter,
    counts: (usize, usize, usize),
    train_seconds: f64,
    resumed: bool,
    set: &CorrectionSet,
) -> toml::Table {
    let final_loss = |losses: &[f64]| losses.last().copied().unwrap_or(f64::NAN);
    let anchors = if training.use_anchors { counts.1 } else { 0 };
    let mut t = toml::Table::new();
    t.insert("corrections".into(), (counts.0 as i64).into());
    t.insert("anchors".into(), (anchors as i64).into());
    t.insert("gate_negatives".into(), (counts.2 as i64).into());
    t.insert(
        "flow_edit_epochs".into(),
        (training.flow_edit.epochs as i64).into(),
    );
    t.insert(
        "flow_edit_final_loss".into(),
        final_loss(&adapter.flow_edit.epoch_loss).into(),
    );
    t.insert(
        "anchor_weight".into(),
        training.flow_edit.anchor_weight.into(),
    );
    t.insert("gate".into(), training.use_gate.into());
    if let Some(g) = &adapter.gate_report {
        t.insert("gate_final_loss".into(), final_loss(&g.epoch_loss).into());
        t.insert("gate_train_accuracy".into(), g.train_accuracy.into());
    }
    t.insert(
        "trainable_parameters".into(),
        (adapter.parameter_count() as i64).into(),
    );
    t.insert("wall_seconds".into(), train_seconds.into());
    t.insert("continued".into(), resumed.into());
    t.insert("episodes".into(), episode_stems(set).into());
    t
}

/// Writes the adapter package to `cfg.out`, announces it when asked, and reports it done;
/// returns the sha256 of its `adapter.toml`.
fn write_package(
    cfg: &FlowCorrectConfig,
    base: &BasePolicy,
    adapter: &TrainedAdapter,
    version: u32,
    training: &AdapterTrainingConfig,
    table: toml::Table,
    report: &mut ProgressReport,
) -> anyhow::Result<String> {
    let dims = &base.package.manifest.dims;
    let signer = cfg
        .signing_key
        .as_deref()
        .map(policy::signing::AdapterSigner::from_file)
        .transpose()?;
    let contents = AdapterContents {
        base_policy_sha256: &base.package.sha256,
        version,
        head: &base.head,
        lora: &adapter.lora,
        gate: &adapter.gate,
        horizon: dims.horizon,
        cond_tokens: dims.cond_tokens,
        gate_threshold: training.gate_threshold,
        training: table,
        signer: signer.as_ref(),
    };
    let sha256 = write_adapter(&cfg.out, &contents)?;
    policy::kill_point::kill_point("trainer:written");
    let abs = std::fs::canonicalize(&cfg.out).unwrap_or_else(|_| cfg.out.clone());
    if cfg.announce {
        super::announce::announce_adapter(&cfg.service_prefix, &abs, version, &sha256)?;
    }
    report.adapter = Some(WrittenAdapter {
        path: abs,
        version,
        sha256: sha256.clone(),
    });
    report.stage(TrainingStage::Done, 0, 0)?;
    Ok(sha256)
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

/// Keeps the progress file (`progress`, `--progress FILE`) up to date: at every stage change, and after an epoch at most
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
            .with_context(|| format!("{}: writing the progress report", path.display()))?;
        self.last_write = Some(Instant::now());
        Ok(())
    }
}
