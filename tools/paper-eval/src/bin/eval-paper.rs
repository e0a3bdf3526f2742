//! The paper's evaluation, all tasks, by one command: see the `paper_eval` library.

use anyhow::Context;
use clap::Parser;
use paper_eval::cache::write_atomic;
use paper_eval::pipeline::{RunOptions, run_task};
use paper_eval::protocol::Settings;
use paper_eval::report::{PaperRun, markdown};
use paper_eval::{figures, trials::TrialRecord};
use std::path::PathBuf;
use std::time::Instant;
use tabletop::task::TaskKind;

/// Run the paper's protocol (§V) on the simulated clock and write Fig. 5 and Tables II–IV
/// beside the paper's. Stages are cached in `--out`: a killed run picks up where it was.
#[derive(Parser)]
struct Args {
    /// Tasks, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "pick-place,pouring,cup-upright,insertion"
    )]
    tasks: Vec<String>,
    /// Trials per ID cell and per hard condition.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// The protocol seed: every draw (placements, teacher, camera noise, x0, trainers) follows
    /// from it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Retraining (RT) epochs (the paper's 500).
    #[arg(long, default_value_t = 500)]
    rt_epochs: usize,
    /// A smoke run: 3 cells, 2 trials, 2 corrections and 1 anchor per condition, short
    /// training (the first task of `--tasks` only).
    #[arg(long)]
    quick: bool,
    /// Folder of base policies: `<policies>/<task>/base`.
    #[arg(long, default_value = "policies")]
    policies: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "data/eval-paper")]
    out: PathBuf,
    /// The trainer binary (default: the `trainer` beside this one).
    #[arg(long)]
    trainer: Option<PathBuf>,
    /// Rollout worker threads (default: the machine's cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// ONNX Runtime threads of FlowCorrect's trainer.
    #[arg(long, default_value_t = 2)]
    trainer_threads: usize,
    /// The scripted teacher also works the controller's gripper trigger while it corrects
    /// (keeps the gripper open until the fingers are around the object, then closes it).
    #[arg(long)]
    teacher_trigger: bool,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let command = format!(
        "eval-paper {}",
        std::env::args().skip(1).collect::<Vec<_>>().join(" ")
    );
    let mut tasks: Vec<TaskKind> = a
        .tasks
        .iter()
        .map(|t| TaskKind::from_name(t).with_context(|| format!("unknown task {t:?}")))
        .collect::<anyhow::Result<_>>()?;
    let mut settings = if a.quick {
        tasks.truncate(1);
        Settings::quick(a.seed)
    } else {
        Settings::paper(a.seed, a.trials, a.rt_epochs)
    };
    settings.trigger = a.teacher_trigger;
    let trainer = match a.trainer {
        Some(t) => t,
        None => std::env::current_exe()
            .context("locating this binary")?
            .with_file_name("trainer"),
    };
    anyhow::ensure!(
        trainer.is_file(),
        "{}: no trainer binary (build it: cargo build --release -p trainer, or pass --trainer)",
        trainer.display()
    );
    let workers = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = RunOptions {
        settings: settings.clone(),
        out: a.out.clone(),
        trainer,
        workers,
        trainer_threads: a.trainer_threads,
    };
    let start = Instant::now();
    let mut run = PaperRun {
        command,
        settings,
        tasks: Vec::new(),
        wall_s: 0.0,
    };
    for task in tasks {
        let policy = a.policies.join(task.name()).join("base");
        anyhow::ensure!(
            policy.join("policy.toml").is_file(),
            "{}: no policy package for {} (see policies/README.md for how one is trained)",
            policy.display(),
            task.name()
        );
        let r = run_task(task, &policy, &opts)?;
        let total: f64 = r.stages.iter().map(|s| s.wall_s).sum();
        println!(
            "{}: done in {total:.0} s (stages, cached ones at their first run's time)",
            task.name()
        );
        run.tasks.push(r);
        run.wall_s = start.elapsed().as_secs_f64();
        write(&a.out, &run)?;
    }
    println!("{}", markdown(&run));
    println!("report in {}", a.out.join("report.md").display());
    Ok(())
}

/// Writes the report, the pictures, the whole run and every trial into `out`.
fn write(out: &std::path::Path, run: &PaperRun) -> anyhow::Result<()> {
    write_atomic(&out.join("report.md"), markdown(run).as_bytes())?;
    write_atomic(&out.join("run.json"), &serde_json::to_vec_pretty(run)?)?;
    let trials: Vec<serde_json::Value> = run
        .tasks
        .iter()
        .flat_map(|t| {
            t.evaluations.iter().flat_map(move |(v, recs)| {
                recs.iter().map(move |r: &TrialRecord| {
                    serde_json::json!({"task": t.task, "policy": v.name(), "trial": r})
                })
            })
        })
        .collect();
    write_atomic(&out.join("trials.json"), &serde_json::to_vec(&trials)?)?;
    figures::fig5(&out.join("fig5.png"), run)?;
    figures::heat_map(&out.join("heat-map.png"), run)?;
    Ok(())
}
