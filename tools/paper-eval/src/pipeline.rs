//! One task through the protocol, stage by stage, each cached (see [`crate::cache`]):
//!
//! 1. `select`: the base policy on the ID cells and the OOD candidates, on the selection seed;
//!    the three lowest cells are ID-hard1–3, the lowest candidate OOD-hard.
//! 2. `eval-base`: the base policy on the ID cells and OOD-hard, on the reported seeds.
//! 3. `collect`: per hard condition, the scripted teacher's corrected rollouts (through rt-loop's
//!    nudge path) and uncorrected successful anchor rollouts at random workspace placements.
//! 4. `train-<variant>`: FC, FC w/o gate, FC w/o rollouts, RT, RT w/o rollouts, each by the
//!    trainer in its own process, on all four conditions' episodes together.
//! 5. `eval-<variant>`: each on the ID cells and OOD-hard (ID-hard scores are those cells').

use crate::cache::{Cache, StageTime};
use crate::protocol::{
    Condition, Settings, Variant, anchor_rng, correction_seed, eval_trial_seed, hard_cells,
    id_hard, ood_candidates, selection_seed, trainer_seed,
};
use crate::train::{TrainRun, run_trainer, trainer_args};
use crate::trials::{PolicySpec, TrialJob, TrialRecord, by_cell, run_trials, score};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sim_eval::evaluation::recording::record_rollout;
use sim_eval::evaluation::{PolicyChunkSource, RolloutConfig};
use sim_eval::sim_world::WorldConfig;
use std::path::{Path, PathBuf};
use tabletop::task::{TaskGeometry, TaskKind, grid_placements, random_placement};

/// How a run is carried out (none of it changes a result).
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The protocol's sizes and seed.
    pub settings: Settings,
    /// Output folder (one sub-folder per task).
    pub out: PathBuf,
    /// The trainer binary.
    pub trainer: PathBuf,
    /// Rollout worker threads.
    pub workers: usize,
    /// ONNX Runtime threads of FlowCorrect's trainer.
    pub trainer_threads: usize,
}

/// What the teacher and the anchor search recorded at one condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionData {
    /// The condition.
    pub condition: Condition,
    /// Corrected rollouts recorded.
    pub corrected: usize,
    /// Of those, the ones the teacher's corrections made succeed.
    pub rescued: usize,
    /// Anchor rollouts kept (successful, uncorrected).
    pub anchors: usize,
    /// Anchor rollouts tried.
    pub anchor_tries: usize,
}

/// The selection stage's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// (cell, successes, trials) of the base policy on the selection seed.
    pub cells: Vec<(usize, usize, usize)>,
    /// Each OOD candidate with its successes on the selection seed.
    pub ood: Vec<(Condition, usize)>,
    /// ID-hard1–3 and OOD-hard.
    pub conditions: Vec<Condition>,
}

/// A task's whole result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    /// The task.
    pub task: String,
    /// The base policy package.
    pub policy: PathBuf,
    /// How the hard conditions were chosen.
    pub selection: Selection,
    /// What was recorded for training, per condition.
    pub data: Vec<ConditionData>,
    /// Every variant's training run (not the base's).
    pub training: Vec<TrainRun>,
    /// Every variant's trials: the ID cells and OOD-hard.
    pub evaluations: Vec<(Variant, Vec<TrialRecord>)>,
    /// Each stage's wall time.
    pub stages: Vec<StageTime>,
}

impl TaskResult {
    /// The records of `variant`.
    pub fn records(&self, variant: Variant) -> &[TrialRecord] {
        self.evaluations
            .iter()
            .find(|(v, _)| *v == variant)
            .map(|(_, r)| r.as_slice())
            .unwrap_or(&[])
    }

    /// (successes, trials) of `variant` on the ID cells.
    pub fn id30(&self, variant: Variant) -> (usize, usize) {
        score(self.records(variant), "ID", None)
    }

    /// (successes, trials) of `variant` at each hard condition, ID-hard1–3 then OOD-hard.
    pub fn hard(&self, variant: Variant) -> Vec<(usize, usize)> {
        let r = self.records(variant);
        self.selection
            .conditions
            .iter()
            .map(|c| match c.cell {
                Some(cell) => score(r, "ID", Some(cell)),
                None => score(r, &c.name(), None),
            })
            .collect()
    }
}

/// The package's identity for cache keys: the sha256 of its `policy.toml` (which holds the
/// sha256 of every file of the package).
pub fn package_id(dir: &Path) -> anyhow::Result<String> {
    let path = dir.join("policy.toml");
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(hex::encode(Sha256::digest(&bytes)))
}

fn bar(len: usize, task: TaskKind, stage: &str) -> ProgressBar {
    let b = ProgressBar::new(len as u64);
    let style = ProgressStyle::with_template("{prefix:>28} [{bar:30}] {pos}/{len} {elapsed}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    b.set_style(style);
    b.set_prefix(format!("{} {stage}", task.name()));
    b
}

fn id_jobs(settings: &Settings, seed: u64) -> Vec<TrialJob> {
    let cells = grid_placements();
    let mut jobs = Vec::new();
    for &c in &settings.cells {
        for t in 0..settings.trials {
            jobs.push(TrialJob {
                condition: "ID".into(),
                cell: Some(c),
                xy: [cells[c].xy.x, cells[c].xy.y],
                short_cup: false,
                trial: t,
                seed: sim_eval::evaluation::grid::trial_seed(seed, c, t),
            });
        }
    }
    jobs
}

fn condition_jobs(c: &Condition, name: &str, trials: usize, seed: u64) -> Vec<TrialJob> {
    (0..trials)
        .map(|t| TrialJob {
            condition: name.to_string(),
            cell: None,
            xy: c.xy,
            short_cup: c.short_cup,
            trial: t,
            seed: eval_trial_seed(seed, c, t),
        })
        .collect()
}

/// Runs the protocol for `task` with its base policy at `policy`; results and episodes go to
/// `<out>/<task>/`.
pub fn run_task(task: TaskKind, policy: &Path, opts: &RunOptions) -> anyhow::Result<TaskResult> {
    let s = &opts.settings;
    let dir = opts.out.join(task.name());
    let mut cache = Cache::new(&dir)?;
    let policy_id = package_id(policy)?;
    let base = PolicySpec {
        policy: policy.to_path_buf(),
        adapter: None,
    };
    let sel_key = (&policy_id, s.seed, s.trials, &s.cells, s.ood_candidates);
    let selection: Selection =
        cache.stage("select", &sel_key, || select(task, &base, s, opts.workers))?;
    let ood = *selection
        .conditions
        .last()
        .context("the selection holds no OOD condition")?;
    let eval_jobs = [
        id_jobs(s, s.seed),
        condition_jobs(&ood, &ood.name(), s.trials, s.seed),
    ]
    .concat();
    let evaluate = |cache: &mut Cache, v: Variant, spec: &PolicySpec, id: &str| {
        let key = serde_json::json!({
            "policy": id, "seed": s.seed, "trials": s.trials, "cells": s.cells, "ood": ood,
        });
        cache.stage(&format!("eval-{}", v.slug()), &key, || {
            let b = bar(eval_jobs.len(), task, &format!("eval {}", v.name()));
            let r = run_trials(task, spec, &eval_jobs, opts.workers, None, &b);
            b.finish_and_clear();
            r
        })
    };
    let mut evaluations = vec![(
        Variant::Base,
        evaluate(&mut cache, Variant::Base, &base, &policy_id)?,
    )];
    let episodes = dir.join("episodes");
    let collect_key = collect_key(&policy_id, s, &selection.conditions);
    let data: Vec<ConditionData> = cache.stage("collect", &collect_key, || {
        collect(task, policy, &selection.conditions, s, &episodes)
    })?;
    let mut training = Vec::new();
    for variant in Variant::ALL.into_iter().skip(1) {
        let pkg = dir.join("variants").join(variant.slug());
        let tseed = trainer_seed(s.seed, task);
        let args = trainer_args(
            variant,
            s,
            tseed,
            &episodes,
            policy,
            &pkg,
            opts.trainer_threads,
        )
        .context("a variant without training")?;
        let train_key = (&collect_key, &args);
        let run: TrainRun =
            cache.stage(&format!("train-{}", variant.slug()), &train_key, || {
                let log = dir.join(format!("train-{}.log", variant.slug()));
                train(task, variant, &opts.trainer, &args, &pkg, &log)
            })?;
        let spec = variant_spec(variant, policy, &pkg);
        let id = format!("{policy_id}:{}", serde_json::to_string(&train_key)?);
        evaluations.push((variant, evaluate(&mut cache, variant, &spec, &id)?));
        training.push(run);
    }
    Ok(TaskResult {
        task: task.name().to_string(),
        policy: policy.to_path_buf(),
        selection,
        data,
        training,
        evaluations,
        stages: cache.times().to_vec(),
    })
}

/// The collect stage's key: the policy, the seed, the counts, the conditions and the teacher's
/// settings (another teacher makes other corrections).
fn collect_key(policy_id: &str, s: &Settings, conditions: &[Condition]) -> serde_json::Value {
    serde_json::json!({
        "policy": policy_id, "seed": s.seed, "corrections": s.corrections,
        "anchors": s.anchors, "conditions": conditions,
        "teacher": format!("{:?}", s.teacher()),
    })
}

/// What evaluates `variant` trained into `pkg`: an adapter over the base policy at
/// `policy`, or the retrained policy package itself.
fn variant_spec(variant: Variant, policy: &Path, pkg: &Path) -> PolicySpec {
    if variant.is_adapter() {
        PolicySpec {
            policy: policy.to_path_buf(),
            adapter: Some(pkg.to_path_buf()),
        }
    } else {
        PolicySpec {
            policy: pkg.to_path_buf(),
            adapter: None,
        }
    }
}

/// The selection stage: the base policy on the ID cells and on the OOD candidates on the
/// selection seed; the three lowest cells and the lowest candidate are the hard conditions.
fn select(
    task: TaskKind,
    base: &PolicySpec,
    s: &Settings,
    workers: usize,
) -> anyhow::Result<Selection> {
    let sel = selection_seed(s.seed);
    let candidates = ood_candidates(s.seed, task, s.ood_candidates);
    let mut jobs = id_jobs(s, sel);
    for (k, c) in candidates.iter().enumerate() {
        jobs.extend(condition_jobs(c, &format!("OOD{k}"), s.trials, sel));
    }
    let b = bar(jobs.len(), task, "select");
    let rec = run_trials(task, base, &jobs, workers, None, &b)?;
    b.finish_and_clear();
    let cells = by_cell(&rec);
    let ood: Vec<(Condition, usize)> = candidates
        .iter()
        .enumerate()
        .map(|(k, c)| (*c, score(&rec, &format!("OOD{k}"), None).0))
        .collect();
    let flat: Vec<(usize, usize)> = cells.iter().map(|&(c, k, _)| (c, k)).collect();
    let mut conditions: Vec<Condition> = hard_cells(&flat)
        .into_iter()
        .enumerate()
        .map(|(i, c)| id_hard(i as u8 + 1, c))
        .collect();
    let worst = ood
        .iter()
        .min_by_key(|(_, k)| *k)
        .map(|(c, _)| *c)
        .context("no OOD candidate")?;
    conditions.push(worst);
    Ok(Selection {
        cells,
        ood,
        conditions,
    })
}

/// Trains one variant into `pkg` (emptied first) with the trainer binary.
fn train(
    task: TaskKind,
    variant: Variant,
    trainer: &Path,
    args: &[String],
    pkg: &Path,
    log: &Path,
) -> anyhow::Result<TrainRun> {
    eprintln!(
        "{} train {}: trainer {}",
        task.name(),
        variant.name(),
        args.join(" ")
    );
    if pkg.exists() {
        std::fs::remove_dir_all(pkg).with_context(|| format!("removing {}", pkg.display()))?;
    }
    if let Some(parent) = pkg.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    run_trainer(trainer, variant, args, pkg, log)
}

/// Records the corrected rollouts and anchors of every condition into `episodes` (emptied
/// first): per condition `settings.corrections` teacher-corrected rollouts at the condition,
/// and up to `settings.anchors` successful uncorrected rollouts at random workspace placements
/// (at most six tries per anchor), with seeds apart from the evaluation's.
fn collect(
    task: TaskKind,
    policy: &Path,
    conditions: &[Condition],
    s: &Settings,
    episodes: &Path,
) -> anyhow::Result<Vec<ConditionData>> {
    if episodes.exists() {
        std::fs::remove_dir_all(episodes)
            .with_context(|| format!("removing {}", episodes.display()))?;
    }
    std::fs::create_dir_all(episodes)
        .with_context(|| format!("creating {}", episodes.display()))?;
    let mut src = PolicyChunkSource::load(policy, None, 1)?;
    let id = src.runner().policy_id();
    let per = s.corrections + 6 * s.anchors;
    let b = bar(per * conditions.len(), task, "collect");
    let mut out = Vec::new();
    for (i, c) in conditions.iter().enumerate() {
        let g = c.geometry(task);
        let labels = [format!("condition={}", c.name())];
        let mut rescued = 0;
        for k in 0..s.corrections {
            let w = WorldConfig::new(g, c.placement(), correction_seed(s.seed, i, k));
            let path = episodes.join(format!("corrected-{i}-{k:02}.mcap"));
            let teacher = Some(s.teacher());
            let (r, _) = record_rollout(
                &RolloutConfig::new(w),
                &mut src,
                teacher,
                &path,
                id,
                0,
                &labels,
            )
            .with_context(|| format!("recording {}", path.display()))?;
            rescued += usize::from(r.success());
            b.inc(1);
        }
        let mut rng = anchor_rng(s.seed, i);
        let (mut kept, mut tries) = (0, 0);
        while kept < s.anchors && tries < 6 * s.anchors {
            let p = random_placement(&mut rng, 0.0);
            let w = WorldConfig::new(TaskGeometry::paper(task), p, rng.random());
            let path = episodes.join(format!("anchor-{i}-{tries:02}.mcap"));
            let (r, file) = record_rollout(
                &RolloutConfig::new(w),
                &mut src,
                None,
                &path,
                id,
                0,
                &labels,
            )
            .with_context(|| format!("recording {}", path.display()))?;
            tries += 1;
            b.inc(1);
            if r.success() {
                kept += 1;
            } else {
                std::fs::remove_file(&file)
                    .with_context(|| format!("removing {}", file.display()))?;
            }
        }
        b.inc((per - s.corrections - tries) as u64);
        out.push(ConditionData {
            condition: *c,
            corrected: s.corrections,
            rescued,
            anchors: kept,
            anchor_tries: tries,
        });
    }
    b.finish_and_clear();
    Ok(out)
}
