//! Rollouts of one policy on many (placement, seed) pairs, spread over worker threads, each
//! with its own policy source. Every rollout reseeds its source from its world seed, so the
//! results do not depend on which worker ran which trial, nor on how many workers there are.

use crate::protocol::task_geometry;
use anyhow::Context;
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use sim_eval::evaluation::{PolicyChunkSource, RolloutConfig, run_rollout};
use sim_eval::sim_world::{WorldConfig, sub_seed};
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use tabletop::task::{Placement, TaskKind};
use tabletop::teacher::{Teacher, TeacherConfig};

/// One rollout to run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialJob {
    /// What it evaluates: `ID` (a grid cell) or a condition's name.
    pub condition: String,
    /// The grid cell, for ID trials.
    pub cell: Option<usize>,
    /// The object's start (x, y), m.
    pub xy: [f64; 2],
    /// Pouring's shorter cup.
    pub short_cup: bool,
    /// Trial number within its cell or condition.
    pub trial: usize,
    /// The world seed (placement noise, camera noise, x0).
    pub seed: u64,
}

impl TrialJob {
    /// The world this job's rollout runs in.
    pub fn world(&self, task: TaskKind) -> WorldConfig {
        let place = Placement::at(self.xy[0], self.xy[1]);
        WorldConfig::new(task_geometry(task, self.short_cup), place, self.seed)
    }
}

/// What one rollout did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// The job.
    #[serde(flatten)]
    pub job: TrialJob,
    /// The task's success rule held at the end.
    pub success: bool,
    /// Which part of the rule decided.
    pub reason: String,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// 125 Hz cycles the envelope clamped, of `servo_cycles`.
    pub clamped_cycles: u64,
    /// 125 Hz servo cycles.
    pub servo_cycles: u64,
    /// Teacher button presses (0 without a teacher).
    #[serde(default)]
    pub presses: u32,
    /// How it failed, in words (the judgement, why the object was never held, why the loop
    /// stopped); empty on success.
    #[serde(default)]
    pub failure: String,
}

/// A policy to evaluate: a package and optionally an adapter over it.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicySpec {
    /// Policy package folder.
    pub policy: PathBuf,
    /// Adapter package folder.
    pub adapter: Option<PathBuf>,
}

/// Runs `jobs` with `spec` on `workers` threads, corrected by the scripted teacher when
/// `teacher` is given (seeded from each world's seed, as recorded rollouts are); `bar`
/// advances per finished rollout. The records come back in the jobs' order.
pub fn run_trials(
    task: TaskKind,
    spec: &PolicySpec,
    jobs: &[TrialJob],
    workers: usize,
    teacher: Option<TeacherConfig>,
    bar: &ProgressBar,
) -> anyhow::Result<Vec<TrialRecord>> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<TrialRecord>>> = Mutex::new(vec![None; jobs.len()]);
    let workers = workers.clamp(1, jobs.len().max(1));
    std::thread::scope(|s| -> anyhow::Result<()> {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let (next, out) = (&next, &out);
                std::thread::Builder::new()
                    .name(format!("trials-{w}"))
                    .spawn_scoped(s, move || -> anyhow::Result<()> {
                        let mut src =
                            PolicyChunkSource::load(&spec.policy, spec.adapter.as_deref(), 1)?;
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            let Some(job) = jobs.get(i) else { break };
                            let rec = run_one(task, job, teacher, &mut src)?;
                            out.lock().expect("no worker panicked")[i] = Some(rec);
                            bar.inc(1);
                        }
                        Ok(())
                    })
                    .context("starting a trial worker")
            })
            .collect::<anyhow::Result<_>>()?;
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("a trial worker panicked"))??;
        }
        Ok(())
    })?;
    out.into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|r| r.context("a trial was not run"))
        .collect()
}

fn run_one(
    task: TaskKind,
    job: &TrialJob,
    teacher: Option<TeacherConfig>,
    src: &mut PolicyChunkSource,
) -> anyhow::Result<TrialRecord> {
    let world = job.world(task);
    let mut t = teacher.map(|c| Teacher::new(c, sub_seed(job.seed, 9)));
    let r = run_rollout(&RolloutConfig::new(world), src, t.as_mut(), None)
        .with_context(|| format!("{} trial {} (seed {})", job.condition, job.trial, job.seed))?;
    Ok(TrialRecord {
        job: job.clone(),
        success: r.success(),
        reason: r.judgement.reason.to_string(),
        duration_s: r.duration_ns as f64 * 1e-9,
        clamped_cycles: r.command.clamped_cycles,
        servo_cycles: r.command.servo_cycles,
        presses: r.presses,
        failure: r.failure(),
    })
}

/// Successes and trials of the records whose condition is `condition` (and, for ID, whose
/// cell is `cell`).
pub fn score(records: &[TrialRecord], condition: &str, cell: Option<usize>) -> (usize, usize) {
    let sel = records
        .iter()
        .filter(|r| r.job.condition == condition && (cell.is_none() || r.job.cell == cell));
    sel.fold((0, 0), |(k, n), r| (k + usize::from(r.success), n + 1))
}

/// Successes per ID cell: (cell, successes, trials), in cell order.
pub fn by_cell(records: &[TrialRecord]) -> Vec<(usize, usize, usize)> {
    let mut cells: Vec<usize> = records.iter().filter_map(|r| r.job.cell).collect();
    cells.sort_unstable();
    cells.dedup();
    cells
        .into_iter()
        .map(|c| {
            let (k, n) = score(records, "ID", Some(c));
            (c, k, n)
        })
        .collect()
}
