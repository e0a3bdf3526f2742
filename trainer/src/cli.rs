//! The `trainer` command line: one subcommand per job (a clap enum, so later jobs add a variant).

use crate::flowcorrect::command::correct;
use crate::flowcorrect::config::{CorrectConfigError, FlowCorrectConfig};
use crate::policy::base::train_base;
use crate::policy::{EpochLog, Progress, TrainerConfig};
use crate::retrain::{RetrainArgs, run_retrain};
use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

/// FlowCorrect-rs trainer.
#[derive(Debug, Parser)]
#[command(name = "trainer", version, about)]
pub struct Cli {
    /// The job to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The trainer's jobs, one subcommand each.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a base policy on a task's demonstrations and write its policy package.
    Base(BaseArgs),
    /// FlowCorrect: train an adapter package (LoRA flow edit and gate) from corrected rollouts.
    #[command(after_help = correct_defaults_help())]
    Correct(Box<CorrectArgs>),
    /// The retrain baseline: fine-tune the whole base policy on the same corrections.
    Retrain(RetrainArgs),
    /// Announce an adapter package already written (by `correct`) to inference.
    Announce(AnnounceArgs),
    /// Make an ed25519 key pair for signing adapters (`correct --signing-key`) and checking
    /// them (inference's `--adapter-public-key`).
    Keygen(KeygenArgs),
    /// Check the replay invariant of a folder of recordings: every chunk re-run from its
    /// logged x0 on its observations reproduces the logged actions (and gate).
    ReplayCheck(ReplayCheckArgs),
}

/// Arguments of `trainer replay-check`.
#[derive(Debug, Args)]
pub struct ReplayCheckArgs {
    /// Folder of episode files (searched recursively).
    #[arg(long)]
    pub data: PathBuf,
    /// The policy package the recordings were made with.
    #[arg(long)]
    pub policy: PathBuf,
    /// Adapter packages the recordings' adapted chunks name (repeatable).
    #[arg(long)]
    pub adapter: Vec<PathBuf>,
    /// Largest deviation of an action entry or gate α that still passes.
    #[arg(long, default_value_t = 1e-5)]
    pub tolerance: f32,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// Arguments of `trainer keygen`.
#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// The secret key file to create (mode 600; refused if it exists).
    #[arg(long)]
    pub secret: PathBuf,
    /// The public key file to create.
    #[arg(long)]
    pub public: PathBuf,
}

/// Arguments of `trainer announce`.
#[derive(Debug, Args)]
pub struct AnnounceArgs {
    /// Adapter package folder (verified before it is announced).
    #[arg(long, required_unless_present = "unload")]
    pub adapter: Option<PathBuf>,
    /// Tell inference to drop its adapter and serve the base policy instead.
    #[arg(long, conflicts_with = "adapter")]
    pub unload: bool,
    /// iceoryx2 service prefix of the inference process.
    #[arg(long, default_value = "")]
    pub service_prefix: String,
}

/// Arguments of `trainer correct`: a configuration file (or the defaults) and flags that
/// override single keys of it ([`CorrectArgs::config`]).
#[derive(Clone, Debug, Default, Args)]
pub struct CorrectArgs {
    /// Configuration file (TOML, the keys of `FlowCorrectConfig`); the defaults apply without
    /// one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder of episode files (corrected rollouts and successful rollouts): `data`.
    #[arg(long, required_unless_present = "config")]
    pub data: Option<PathBuf>,
    /// Base policy package folder: `base`.
    #[arg(long, required_unless_present = "config")]
    pub base: Option<PathBuf>,
    /// Adapter package folder to write: `out`.
    #[arg(long, required_unless_present = "config")]
    pub out: Option<PathBuf>,
    /// Only episodes of these tasks (replaces `selection.tasks`).
    #[arg(long)]
    pub task: Vec<String>,
    /// Only episodes with all of these labels (replaces `selection.labels`).
    #[arg(long)]
    pub label: Vec<String>,
    /// Only these episodes, by file stem (replaces `selection.episodes`).
    #[arg(long)]
    pub episode: Vec<String>,
    /// At most this many anchor samples: `selection.max_anchors`.
    #[arg(long)]
    pub max_anchors: Option<usize>,
    /// Episodes with any of these labels give no anchors, for the condition being corrected
    /// (replaces `selection.no_anchor_labels`).
    #[arg(long)]
    pub no_anchor_label: Vec<String>,
    /// Stage 1 loss weight of each anchor sample relative to a correction sample:
    /// `flow_edit.anchor_weight` (unset: all anchors together weigh a fifth of all
    /// corrections, at most 1 each).
    #[arg(long)]
    pub anchor_weight: Option<f64>,
    /// LoRA rank: `flow_edit.rank`.
    #[arg(long)]
    pub rank: Option<usize>,
    /// LoRA scale: `flow_edit.scale`.
    #[arg(long)]
    pub scale: Option<f64>,
    /// Stage 1 epochs: `flow_edit.epochs`.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Stage 1 learning rate: `flow_edit.lr`.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Stage 2 epochs: `gate.epochs`.
    #[arg(long)]
    pub gate_epochs: Option<usize>,
    /// Ambiguity penalty λ: `gate.lambda`.
    #[arg(long)]
    pub gate_lambda: Option<f64>,
    /// Ablation: no gate, the edit always applies (sets `use_gate = false`).
    #[arg(long)]
    pub no_gate: bool,
    /// Ablation: no anchor rollouts (sets `use_anchors = false`).
    #[arg(long)]
    pub no_anchors: bool,
    /// Continue from the adapter at `--out` instead of starting fresh (sets `resume`).
    #[arg(long)]
    pub resume: bool,
    /// Announce the package to inference when written (sets `announce`).
    #[arg(long)]
    pub announce: bool,
    /// iceoryx2 service prefix for the announcement: `service_prefix`.
    #[arg(long)]
    pub service_prefix: Option<String>,
    /// ONNX Runtime threads for the encoder and the trunk: `threads`.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Most samples per trunk call, 0 to size it from the policy: `trunk_batch`.
    #[arg(long)]
    pub trunk_batch: Option<usize>,
    /// Seed: `seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Keep a progress report (JSON) in this file: `progress`.
    #[arg(long)]
    pub progress: Option<PathBuf>,
    /// Sign the package with the ed25519 key in this file: `signing_key`.
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
}

impl CorrectArgs {
    /// The configuration: the file (or the defaults) with these flags applied, validated.
    pub fn config(&self) -> Result<FlowCorrectConfig, CorrectConfigError> {
        let mut c = match &self.config {
            Some(path) => FlowCorrectConfig::load(path)?,
            None => FlowCorrectConfig::default(),
        };
        self.apply_to(&mut c);
        c.validate()?;
        Ok(c)
    }

    /// Overrides the keys of `c` these flags give (a list flag replaces the list when given,
    /// a switch only ever turns its setting on).
    pub fn apply_to(&self, c: &mut FlowCorrectConfig) {
        fn set<T: Clone>(key: &mut T, flag: &Option<T>) {
            if let Some(v) = flag {
                *key = v.clone();
            }
        }
        fn set_list(key: &mut Vec<String>, flag: &[String]) {
            if !flag.is_empty() {
                *key = flag.to_vec();
            }
        }
        set(&mut c.data, &self.data);
        set(&mut c.base, &self.base);
        set(&mut c.out, &self.out);
        set_list(&mut c.selection.tasks, &self.task);
        set_list(&mut c.selection.labels, &self.label);
        set_list(&mut c.selection.episodes, &self.episode);
        set_list(&mut c.selection.no_anchor_labels, &self.no_anchor_label);
        if self.max_anchors.is_some() {
            c.selection.max_anchors = self.max_anchors;
        }
        if self.anchor_weight.is_some() {
            c.flow_edit.anchor_weight = self.anchor_weight;
        }
        set(&mut c.flow_edit.rank, &self.rank);
        set(&mut c.flow_edit.scale, &self.scale);
        set(&mut c.flow_edit.epochs, &self.epochs);
        set(&mut c.flow_edit.lr, &self.lr);
        set(&mut c.gate.epochs, &self.gate_epochs);
        set(&mut c.gate.lambda, &self.gate_lambda);
        c.use_gate &= !self.no_gate;
        c.use_anchors &= !self.no_anchors;
        c.resume |= self.resume;
        c.announce |= self.announce;
        set(&mut c.service_prefix, &self.service_prefix);
        set(&mut c.threads, &self.threads);
        set(&mut c.trunk_batch, &self.trunk_batch);
        set(&mut c.seed, &self.seed);
        if self.progress.is_some() {
            c.progress.clone_from(&self.progress);
        }
        if self.signing_key.is_some() {
            c.signing_key.clone_from(&self.signing_key);
        }
    }
}

/// `trainer correct --help`'s epilogue: the defaults, as a configuration file.
fn correct_defaults_help() -> String {
    format!(
        "Defaults (the keys of a --config file; a flag overrides its key):\n\n{}",
        FlowCorrectConfig::default().to_toml().unwrap_or_default()
    )
}

/// Arguments of `trainer base`.
#[derive(Debug, Args)]
pub struct BaseArgs {
    /// Task, as the episode files name it.
    #[arg(long, value_parser = ["pick-place", "pouring", "cup-upright", "insertion"])]
    pub task: String,
    /// Configuration file (sizes, epochs, learning rate, paths); defaults apply when absent.
    #[arg(long, default_value = "trainer/trainer.toml")]
    pub config: PathBuf,
    /// Folder of demonstration episodes (default: `<paths.demonstrations>/<task>`).
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Package folder to write (default: `<paths.packages>/<task>/base`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override the configured epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue from this policy package's weights (same task and sizes) for `epochs` more.
    #[arg(long)]
    pub init: Option<PathBuf>,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Base(a) => base(a),
        Command::Correct(a) => run_correct_command(&a),
        Command::Retrain(a) => run_retrain_command(&a),
        Command::Announce(a) => announce(a),
        Command::Keygen(a) => keygen(&a),
        Command::ReplayCheck(a) => replay_check(&a),
    }
}

/// `trainer replay-check`: the report printed; an error when the invariant does not hold.
fn replay_check(a: &ReplayCheckArgs) -> anyhow::Result<()> {
    let mut r = crate::replay::Replayer::new(&a.policy, &a.adapter, a.threads)?;
    let report = crate::replay::replay_folder(&mut r, &a.data, a.tolerance)?;
    println!(
        "replay-check: {} chunks re-run ({} adapted); worst action deviation {:.3e} ({}); worst gate α deviation {:.3e}; {} gate decisions differ; {} chunks not checked",
        report.checked,
        report.adapted,
        report.worst_action,
        report.worst_at,
        report.worst_alpha,
        report.gate_mismatches.len(),
        report.unchecked.len()
    );
    for u in &report.unchecked {
        println!("  not checked: {u}");
    }
    for (at, d) in &report.violations {
        println!("  off by {d:.3e}: {at}");
    }
    for g in &report.gate_mismatches {
        println!("  gate differs: {g}");
    }
    anyhow::ensure!(report.checked > 0, "no chunk could be re-run");
    anyhow::ensure!(
        report.worst_action <= a.tolerance && report.worst_alpha <= a.tolerance,
        "the replay invariant does not hold: worst deviation {:.3e} > {:.1e}",
        report.worst_action.max(report.worst_alpha),
        a.tolerance
    );
    anyhow::ensure!(
        report.gate_mismatches.is_empty(),
        "{} gate decisions differ",
        report.gate_mismatches.len()
    );
    Ok(())
}

/// `trainer correct`: the configuration with the flags applied, trained and written.
fn run_correct_command(a: &CorrectArgs) -> anyhow::Result<()> {
    let cfg = a.config()?;
    let s = correct(&cfg)?;
    println!(
        "adapter v{} written to {} (sha256 {}): {} corrections, {} anchors, {} gate negatives, {} trainable parameters, {:.1} s",
        s.version,
        cfg.out.display(),
        s.sha256,
        s.counts.0,
        s.counts.1,
        s.counts.2,
        s.adapter.parameter_count(),
        s.train_seconds
    );
    Ok(())
}

/// `trainer keygen`: a fresh ed25519 key pair from the operating system's random source.
fn keygen(a: &KeygenArgs) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut seed = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut seed))
        .context("reading /dev/urandom")?;
    let signer = policy::signing::AdapterSigner::new(&seed);
    let hex = hex::encode(seed);
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&a.secret)
        .and_then(|mut f| writeln!(f, "{hex}"))
        .with_context(|| a.secret.display().to_string())?;
    std::fs::write(&a.public, format!("{}\n", signer.public_key_hex()))
        .with_context(|| a.public.display().to_string())?;
    println!(
        "secret key {} (keep it on the training machine), public key {}",
        a.secret.display(),
        a.public.display()
    );
    Ok(())
}

/// `trainer announce`: an unload, or a verified package announced with its manifest's hash.
fn announce(a: AnnounceArgs) -> anyhow::Result<()> {
    match a {
        AnnounceArgs {
            unload: true,
            service_prefix,
            ..
        } => {
            crate::flowcorrect::announce::announce_unload(&service_prefix)?;
            println!("unload announced");
            Ok(())
        }
        AnnounceArgs {
            adapter: Some(adapter),
            service_prefix,
            ..
        } => {
            // The package is verified here (every file against its hash) and announced with
            // the hash of its manifest, which inference checks again before it loads it.
            let pkg = policy::package::AdapterPackage::load(&adapter)?;
            let abs = std::fs::canonicalize(&adapter)
                .with_context(|| format!("{}: cannot resolve the path", adapter.display()))?;
            crate::flowcorrect::announce::announce_adapter(
                &service_prefix,
                &abs,
                pkg.manifest.version,
                &pkg.sha256,
            )?;
            println!(
                "adapter v{} at {} announced (sha256 {})",
                pkg.manifest.version,
                abs.display(),
                pkg.sha256
            );
            Ok(())
        }
        _ => anyhow::bail!("announce: --adapter DIR or --unload"),
    }
}

/// The progress bar of the candle training runs (`trainer base`, `trainer retrain`).
fn step_bar() -> ProgressBar {
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}  eta {eta}",
        )
        .expect("valid progress template"),
    );
    bar
}

/// `trainer retrain`: the whole policy fine-tuned on the corrections and written.
fn run_retrain_command(a: &RetrainArgs) -> anyhow::Result<()> {
    let bar = step_bar();
    let r = run_retrain(a, &mut |p: &Progress| {
        bar.set_length(p.total_steps as u64);
        bar.set_position(p.step as u64);
        bar.set_message(format!(
            "epoch {}/{}  loss {:.4}",
            p.epoch + 1,
            p.epochs,
            p.loss
        ));
    })?;
    bar.finish();
    println!(
        "retrained policy written to {} (sha256 {}): {} windows, {} steps, loss {:.4} → {:.4}, {} trainable parameters, {:.1} s",
        a.out.display(),
        r.sha256,
        r.summary.samples,
        r.summary.steps,
        r.summary.first_epoch_loss,
        r.summary.last_epoch_loss,
        r.parameters,
        r.summary.wall_s
    );
    Ok(())
}

fn base(a: BaseArgs) -> anyhow::Result<()> {
    let mut cfg = if a.config.exists() {
        TrainerConfig::load(&a.config)?
    } else {
        eprintln!(
            "trainer: {} not found, using the built-in defaults",
            a.config.display()
        );
        TrainerConfig::default()
    };
    cfg.train.epochs = a.epochs.unwrap_or(cfg.train.epochs);
    cfg.validate()?;
    let demos = a
        .demos
        .unwrap_or_else(|| PathBuf::from(&cfg.paths.demonstrations).join(&a.task));
    let packages = PathBuf::from(&cfg.paths.packages);
    let out = a.out.unwrap_or_else(|| packages.join(&a.task).join("base"));
    let bar = step_bar();
    let mut log = (!std::io::stderr().is_terminal()).then(|| EpochLog::new(10));
    let mut progress = |p: &Progress| {
        if let Some(line) = log.as_mut().and_then(|l| l.line(p)) {
            eprintln!("trainer: {line}");
        }
        bar.set_length(p.total_steps as u64);
        bar.set_position(p.step as u64);
        bar.set_message(format!(
            "epoch {}/{}  loss {:.4}  (epoch mean {:.4})",
            p.epoch + 1,
            p.epochs,
            p.loss,
            p.epoch_loss
        ));
    };
    let r = train_base(
        &a.task,
        &demos,
        &out,
        &cfg.policy,
        &cfg.train,
        a.init.as_deref(),
        &mut progress,
    )?;
    bar.finish();
    println!(
        "trained {} on {} demonstrations ({} windows, {} steps, loss {:.4} → {:.4}) in {:.1} s",
        a.task,
        r.demonstrations,
        r.summary.samples,
        r.summary.steps,
        r.summary.first_epoch_loss,
        r.summary.last_epoch_loss,
        r.summary.wall_s
    );
    let (dir, sha) = (r.package.display(), r.sha256);
    println!("policy package written to {dir} (sha256 {sha})");
    Ok(())
}
