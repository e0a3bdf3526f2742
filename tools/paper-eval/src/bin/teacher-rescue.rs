//! How often the scripted teacher rescues the base policy: at each given condition, the same
//! world seeds run uncorrected and corrected through rt-loop's nudge path; prints both counts
//! and how the corrected rollouts that still failed went wrong.

use clap::Parser;
use indicatif::ProgressBar;
use paper_eval::protocol::{Condition, correction_seed, id_hard, ood_candidates};
use paper_eval::trials::{PolicySpec, TrialJob, run_trials};
use std::path::PathBuf;
use tabletop::task::TaskKind;
use tabletop::teacher::TeacherConfig;

/// Measure the scripted teacher's rescue rate at grid cells and OOD candidates.
#[derive(Parser)]
struct Args {
    /// Task name.
    #[arg(long, default_value = "pick-place")]
    task: String,
    /// Policy package (default: policies/<task>/base).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Grid cells, comma-separated.
    #[arg(long, value_delimiter = ',')]
    cells: Vec<usize>,
    /// Also this many of the protocol's OOD candidates.
    #[arg(long, default_value_t = 0)]
    ood: usize,
    /// Rollouts per condition.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Seed (the corrected rollouts' seeds of `eval-paper --seed`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// The teacher leaves the gripper to the policy (no trigger).
    #[arg(long)]
    no_trigger: bool,
    /// Also record the corrected rollouts that failed as episode files here (see
    /// `episode-table`).
    #[arg(long)]
    record: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let task =
        TaskKind::from_name(&a.task).ok_or_else(|| anyhow::anyhow!("unknown task {:?}", a.task))?;
    let policy = a
        .policy
        .unwrap_or_else(|| PathBuf::from("policies").join(task.name()).join("base"));
    let mut conditions: Vec<Condition> = a.cells.iter().map(|&c| id_hard(1, c)).collect();
    conditions.extend(ood_candidates(a.seed, task, a.ood));
    let jobs: Vec<TrialJob> = conditions
        .iter()
        .enumerate()
        .flat_map(|(i, c)| {
            (0..a.trials).map(move |k| TrialJob {
                condition: format!("{i}"),
                cell: c.cell,
                xy: c.xy,
                short_cup: c.short_cup,
                trial: k,
                seed: correction_seed(a.seed, i, k),
            })
        })
        .collect();
    let workers = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let spec = PolicySpec {
        policy,
        adapter: None,
    };
    let bar = ProgressBar::new(2 * jobs.len() as u64);
    let base = run_trials(task, &spec, &jobs, workers, None, &bar)?;
    let teacher = TeacherConfig {
        use_trigger: !a.no_trigger,
        ..TeacherConfig::default()
    };
    let taught = run_trials(task, &spec, &jobs, workers, Some(teacher), &bar)?;
    bar.finish_and_clear();
    let (mut all_b, mut all_t) = (0, 0);
    for (i, c) in conditions.iter().enumerate() {
        let name = format!("{i}");
        let pick = |r: &[paper_eval::trials::TrialRecord]| {
            r.iter()
                .filter(|x| x.job.condition == name)
                .cloned()
                .collect::<Vec<_>>()
        };
        let (b, t) = (pick(&base), pick(&taught));
        let kb = b.iter().filter(|r| r.success).count();
        let kt = t.iter().filter(|r| r.success).count();
        all_b += kb;
        all_t += kt;
        let at = match c.cell {
            Some(cell) => format!("cell {cell:2}"),
            None if c.short_cup => "short cup".into(),
            None => "OOD    ".into(),
        };
        println!(
            "{at} ({:+.3}, {:+.3}): base {kb}/{n}, with the teacher {kt}/{n}",
            c.xy[0],
            c.xy[1],
            n = t.len()
        );
        for r in t.iter().filter(|r| !r.success) {
            println!(
                "    trial {}: {} presses, {}",
                r.job.trial, r.presses, r.failure
            );
        }
    }
    println!(
        "total: base {all_b}/{n}, with the teacher {all_t}/{n}",
        n = jobs.len()
    );
    if let Some(dir) = &a.record {
        record_failures(task, &spec, &jobs, &taught, teacher, dir)?;
    }
    Ok(())
}

/// Records again, one by one, the corrected rollouts that failed, into `dir`.
fn record_failures(
    task: TaskKind,
    spec: &PolicySpec,
    jobs: &[TrialJob],
    taught: &[paper_eval::trials::TrialRecord],
    teacher: TeacherConfig,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    use sim_eval::evaluation::{PolicyChunkSource, RolloutConfig, recording::record_rollout};
    std::fs::create_dir_all(dir)?;
    let mut src = PolicyChunkSource::load(&spec.policy, None, 1)?;
    for (job, r) in jobs.iter().zip(taught).filter(|(_, r)| !r.success) {
        let w = job.world(task);
        let path = dir.join(format!("c{}-t{:02}.mcap", job.condition, job.trial));
        let (again, file) = record_rollout(
            &RolloutConfig::new(w),
            &mut src,
            Some(teacher),
            &path,
            0,
            0,
            &[],
        )?;
        anyhow::ensure!(
            again.success() == r.success,
            "{}: the recorded rollout differs from the measured one",
            file.display()
        );
        println!("recorded {}: {}", file.display(), r.failure);
    }
    Ok(())
}
