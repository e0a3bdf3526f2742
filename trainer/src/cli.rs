//! The `trainer` command line: one subcommand per job (a clap enum, so later jobs add a variant).

use crate::flowcorrect::command::{CorrectArgs, correct};
use crate::policy::base::train_base;
use crate::policy::{Progress, TrainerConfig};
use crate::retrain::{RetrainArgs, run_retrain};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// FlowCorrect-rs trainer.
#[derive(Debug, Parser)]
#[command(name = "trainer", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a base policy on a task's demonstrations and write its policy package.
    Base(BaseArgs),
    /// FlowCorrect: train an adapter package (LoRA flow edit and gate) from corrected rollouts.
    Correct(CorrectArgs),
    /// The retrain baseline: fine-tune the whole base policy on the same corrections.
    Retrain(RetrainArgs),
    /// Announce an adapter package already written (by `correct`) to inference.
    Announce(AnnounceArgs),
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

/// Arguments of `trainer base`.
#[derive(Debug, Args)]
pub struct BaseArgs {
    /// Task (`pick-place`, `pour`, `upright`, `insert`).
    #[arg(long)]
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
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Base(a) => base(a),
        Command::Correct(a) => {
            let s = correct(&a)?;
            println!(
                "adapter v{} written to {} (sha256 {}): {} corrections, {} anchors, {} gate negatives, {} trainable parameters, {:.1} s",
                s.version,
                a.out.display(),
                s.sha256,
                s.counts.0,
                s.counts.1,
                s.counts.2,
                s.adapter.parameter_count(),
                s.train_seconds
            );
            Ok(())
        }
        Command::Announce(AnnounceArgs {
            unload: true,
            service_prefix,
            ..
        }) => {
            crate::flowcorrect::announce::announce_unload(&service_prefix)?;
            println!("unload announced");
            Ok(())
        }
        Command::Announce(AnnounceArgs {
            adapter: Some(adapter),
            service_prefix,
            ..
        }) => {
            // The package is verified here (every file against its hash) and announced with
            // the hash of its manifest, which inference checks again before it loads it.
            let pkg = policy::package::AdapterPackage::load(&adapter)?;
            let abs = std::fs::canonicalize(&adapter)
                .map_err(|e| anyhow::anyhow!("{}: {e}", adapter.display()))?;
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
        Command::Announce(_) => anyhow::bail!("announce: --adapter DIR or --unload"),
        Command::Retrain(a) => {
            let bar = ProgressBar::new(1);
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}  eta {eta}",
                )
                .expect("valid progress template"),
            );
            let r = run_retrain(&a, &mut |p: &Progress| {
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
    }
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
    if let Some(e) = a.epochs {
        cfg.train.epochs = e;
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    let demos = a
        .demos
        .unwrap_or_else(|| PathBuf::from(&cfg.paths.demonstrations).join(&a.task));
    let out = a.out.unwrap_or_else(|| {
        PathBuf::from(&cfg.paths.packages)
            .join(&a.task)
            .join("base")
    });
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}  eta {eta}",
        )
        .expect("valid progress template"),
    );
    let mut progress = |p: &Progress| {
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
    println!(
        "policy package written to {} (sha256 {})",
        r.package.display(),
        r.sha256
    );
    Ok(())
}
