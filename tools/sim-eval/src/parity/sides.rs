//! The two sides of a parity run: the simulated clock (`run_rollout`, the first trial of each
//! cell recorded) and the live stack (the demo's processes through `run_rollouts`).

use super::ParityArgs;
use super::report::Trial;
use crate::evaluation::grid::trial_seed;
use crate::evaluation::recording::record_rollout;
use crate::evaluation::{PolicyChunkSource, RolloutConfig, run_rollout};
use crate::sim_world::WorldConfig;
use demo::stack::RunLayout;
use demo::story::{RolloutPlan, StorySettings, run_rollouts};
use demo::supervisor::Supervisor;
use demo::world::LiveWorld;
use shm_types::episode::Episode;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use tabletop::task::{TaskGeometry, TaskKind, grid_placements};

/// What one side ran, per cell in the order of `--cells`.
pub(super) struct Side {
    /// The trials of each cell.
    pub(super) trials: Vec<Vec<Trial>>,
    /// Each cell's first trial as recorded.
    pub(super) firsts: Vec<Option<Episode>>,
    /// Why the side stopped before its last trial, if it did.
    pub(super) failure: Option<String>,
}

impl Side {
    /// Nothing run, for `cells` cells.
    pub(super) fn empty(cells: usize) -> Self {
        Self {
            trials: (0..cells).map(|_| Vec::new()).collect(),
            firsts: (0..cells).map(|_| None).collect(),
            failure: None,
        }
    }
}

/// The simulated-clock side: `trials` rollouts per cell, each with its cell's trial seed.
pub(super) fn simulated(
    a: &ParityArgs,
    geometry: TaskGeometry,
    say: &mut dyn FnMut(String),
) -> anyhow::Result<Side> {
    let mut source = PolicyChunkSource::load(&a.policy, a.adapter.as_deref(), 1)?;
    let placements = grid_placements();
    let dir = a.out.join("simulated");
    std::fs::create_dir_all(&dir)?;
    let mut side = Side::empty(0);
    for &cell in &a.cells {
        let mut trials = Vec::new();
        let mut first = None;
        for t in 0..a.trials {
            let seed = trial_seed(a.seed, cell, t);
            let mut cfg = RolloutConfig::new(WorldConfig::new(geometry, placements[cell], seed));
            cfg.max_duration_ns = (a.episode_s * 1e9) as u64;
            // The first trial recorded, for the step-by-step comparison with its live twin.
            let r = if t == 0 {
                let path = dir.join(format!("cell{cell:02}-trial00.mcap"));
                let ids = (
                    source.runner().policy_id(),
                    source.runner().adapter().map_or(0, |x| x.id),
                );
                let (r, path) = record_rollout(&cfg, &mut source, None, &path, ids.0, ids.1, &[])?;
                first = Some(Episode::read(&path)?);
                r
            } else {
                run_rollout(&cfg, &mut source, None, None)?
            };
            trials.push(Trial {
                seed,
                success: r.success(),
                duration_s: r.duration_ns as f64 * 1e-9,
                chunks: r.chunks as usize,
            });
        }
        say(format!(
            "parity: simulated clock, cell {cell}: {}/{}",
            trials.iter().filter(|t| t.success).count(),
            a.trials
        ));
        side.trials.push(trials);
        side.firsts.push(first);
    }
    Ok(side)
}

/// The folder of the stack's binaries: `--bin-dir`, else this executable's.
fn bin_dir(a: &ParityArgs) -> PathBuf {
    a.bin_dir.clone().unwrap_or_else(demo::default_bin_dir)
}

/// The live rollouts: trial by trial, the cells in turn — as the demo alternates its
/// positions, so whatever one rollout leaves behind in the live processes meets the next
/// cell, not the same one.
fn live_plans(a: &ParityArgs) -> Vec<RolloutPlan> {
    let placements = grid_placements();
    let phase = if a.adapter.is_some() {
        demo::report::Phase::After
    } else {
        demo::report::Phase::Before
    };
    let mut plans = Vec::new();
    for t in 0..a.trials {
        for &cell in &a.cells {
            let p = placements[cell];
            plans.push(RolloutPlan {
                phase,
                position: format!("cell{cell:02}"),
                xy: [p.xy.x, p.xy.y],
                teacher: false,
                seed: Some(trial_seed(a.seed, cell, t)),
            });
        }
    }
    plans
}

/// The live side: the demo's stack, one rollout per cell and trial with the same scene seeds.
pub(super) fn live(a: &ParityArgs, stop: &Arc<AtomicBool>) -> anyhow::Result<Side> {
    let layout = RunLayout::fresh(bin_dir(a), a.out.join("live"), TaskKind::PickPlace.name());
    let missing = layout.missing(&["ur-sim", "rt-loop", "inference"]);
    anyhow::ensure!(
        missing.is_empty(),
        "the live side needs {} (not built in {})",
        missing.join(", "),
        layout.bin_dir.display()
    );
    let rt_config = a.rt_config.clone().or_else(|| {
        let p = PathBuf::from("rt-loop/rt-loop.toml");
        p.is_file().then_some(p)
    });
    if let Some(to) = demo::stack::set_aside_previous_run(&layout.run_dir)? {
        println!(
            "parity: the previous live run in {} moved to {}",
            layout.run_dir.display(),
            to.display()
        );
    }
    std::fs::create_dir_all(&layout.run_dir)?;
    let mut sup = Supervisor::new(&layout.run_dir.join("logs"))?;
    let settings = StorySettings {
        layout: layout.clone(),
        policy: a.policy.clone(),
        adapter: a.adapter.clone(),
        robot_host: "127.0.0.1".into(),
        simulated: true,
        rt_config,
        rollouts: 0,
        after: 0,
        corrected: 0,
        anchors: 0,
        hard: [0.0; 2],
        easy: [0.0; 2],
        episode_s: a.episode_s,
        seed: a.seed,
        live_line: false,
        scripted_teacher: true,
    };
    let mut world = LiveWorld::new(
        TaskKind::PickPlace,
        &layout.prefix,
        std::net::SocketAddr::from(([127, 0, 0, 1], layout.nudge_port)),
    );
    let result = run_rollouts(&settings, &mut sup, &mut world, stop, &live_plans(a));
    sup.stop_all(Duration::from_secs(5));
    if let Err(e) = demo::shm_cleanup::remove_services(&layout.prefix) {
        eprintln!("parity: shared memory clean-up failed: {e}");
    }
    let outcome = result?;
    for l in &outcome.report.log {
        println!("  {l}");
    }
    Ok(live_side(a, &outcome))
}

/// The live side's trials per cell from the rollouts' joined episodes.
fn live_side(a: &ParityArgs, outcome: &demo::story::StoryOutcome) -> Side {
    let mut side = Side::empty(a.cells.len());
    for e in &outcome.report.episodes {
        let Some(i) = a
            .cells
            .iter()
            .position(|&c| e.position == format!("cell{c:02}"))
        else {
            continue;
        };
        let steps = &e.episode.steps;
        let duration_s = match (steps.first(), steps.last()) {
            (Some(f), Some(l)) => l.stamp_ns.saturating_sub(f.stamp_ns) as f64 * 1e-9,
            _ => 0.0,
        };
        side.trials[i].push(Trial {
            seed: e.episode.meta.seed,
            success: e.success(),
            duration_s,
            chunks: e.episode.chunks.len(),
        });
        side.firsts[i].get_or_insert_with(|| e.episode.clone());
    }
    side.failure = (!outcome.facts.complete).then(|| {
        outcome
            .facts
            .failure
            .clone()
            .unwrap_or_else(|| "stopped".into())
    });
    side
}
