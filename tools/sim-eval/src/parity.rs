//! Live against simulated-clock parity: the same policy (and adapter) at the same grid cells
//! with the same scene seeds, once on the simulated clock (rt-loop's core, the inference
//! server, the world stepped together, as `eval-grid` runs) and once live (the demo's
//! processes: `ur-sim`, rt-loop at 125 Hz, inference on ONNX Runtime, the scene on iceoryx2),
//! with the success rate of each per cell. The two should agree: a number from the simulated
//! clock is only worth publishing if it predicts what the live stack does.
//!
//! What is the same: the policy package, the adapter, the placement of the object (the grid
//! cell), the scene seed of every trial (camera noise), the longest rollout. What cannot be:
//! the x0 noise (live inference draws one stream for the whole run from its `--seed`; the
//! simulated clock draws per trial), the camera's rate (15 Hz live, 10 Hz on the simulated
//! clock) and the timing of every message. So parity is a statement about rates, checked with
//! their uncertainty, not about paths. For the first trial of each cell the two recorded paths
//! are compared step by step as well: where the measured TCP positions first part by more than
//! [`DIVERGED_M`], and how far apart they get.

/// Distance between the live and the simulated-clock TCP at which their paths count as parted, m.
pub const DIVERGED_M: f64 = 0.01;

use crate::evaluation::grid::trial_seed;
use crate::evaluation::recording::record_rollout;
use crate::evaluation::{PolicyChunkSource, RolloutConfig, run_rollout};
use crate::sim_world::WorldConfig;
use anyhow::Context;
use demo::stack::RunLayout;
use demo::story::{RolloutPlan, StorySettings, run_rollouts};
use demo::supervisor::Supervisor;
use demo::world::LiveWorld;
use serde::Serialize;
use shm_types::episode::Episode;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use tabletop::task::{TaskGeometry, TaskKind, grid_placements};

/// What to compare.
#[derive(Clone, Debug, clap::Parser)]
pub struct ParityArgs {
    /// Policy package folder.
    #[arg(long, default_value = "policies/pick-place/base")]
    pub policy: PathBuf,
    /// Adapter package folder (served from inference's start, and loaded on the simulated
    /// clock).
    #[arg(long)]
    pub adapter: Option<PathBuf>,
    /// Grid cells (comma-separated indices 0–29, row by row, as `eval-grid`; the default is
    /// the demo's hard and easy positions).
    #[arg(long, value_delimiter = ',', default_value = "3,15")]
    pub cells: Vec<usize>,
    /// Trials per cell, on each side.
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// Evaluation seed (each cell and trial draws its scene seed from it, as `eval-grid`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Longest rollout on both sides, s.
    #[arg(long, default_value_t = 20.0)]
    pub episode_s: f64,
    /// Output folder (the live run's recordings and logs, `parity.json`, `parity.md`).
    #[arg(long, default_value = "parity-output")]
    pub out: PathBuf,
    /// Folder holding the built binaries (default: the folder of this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// rt-loop's configuration file (default: `rt-loop/rt-loop.toml` when it exists).
    #[arg(long)]
    pub rt_config: Option<PathBuf>,
    /// Only the simulated clock (no live run).
    #[arg(long)]
    pub simulated_only: bool,
}

/// One trial on one side.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    /// The scene seed.
    pub seed: u64,
    /// Success by the task's rule.
    pub success: bool,
    /// Seconds the rollout ran (simulated or wall).
    pub duration_s: f64,
    /// Chunks rt-loop accepted (simulated) or recorded (live).
    pub chunks: usize,
}

/// One cell, both sides.
#[derive(Clone, Debug, Serialize)]
pub struct CellParity {
    /// Grid index.
    pub cell: usize,
    /// Object position (x, y), m.
    pub xy: [f64; 2],
    /// Simulated-clock trials.
    pub simulated: Vec<Trial>,
    /// Live trials (empty with `--simulated-only`, or where the live run stopped early).
    pub live: Vec<Trial>,
    /// How the first trial's two paths compare (when both sides ran it).
    pub first_pair: Option<PathComparison>,
}

/// Two recorded rollouts compared step by step (10 Hz steps counted from each one's first).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PathComparison {
    /// Steps compared (the shorter recording's).
    pub steps: usize,
    /// The first step at which the measured TCP positions are more than [`DIVERGED_M`] apart
    /// (`None`: never), with its time from the first step, s.
    pub diverged_at: Option<(usize, f64)>,
    /// The largest distance between the two TCP positions over the compared steps, m.
    pub largest_m: f64,
}

/// Compares the measured TCP positions of `a` and `b` step by step.
pub fn compare_paths(a: &Episode, b: &Episode) -> PathComparison {
    let pos = |e: &Episode| -> Vec<[f64; 3]> {
        e.steps
            .iter()
            .map(|s| {
                let m = s.measured.unwrap_or(s.executed);
                [f64::from(m[0]), f64::from(m[1]), f64::from(m[2])]
            })
            .collect()
    };
    let (pa, pb) = (pos(a), pos(b));
    let n = pa.len().min(pb.len());
    let dist: Vec<f64> = (0..n)
        .map(|i| {
            (0..3)
                .map(|k| (pa[i][k] - pb[i][k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let t0 = a.steps.first().map_or(0, |s| s.stamp_ns);
    PathComparison {
        steps: n,
        diverged_at: dist
            .iter()
            .position(|&d| d > DIVERGED_M)
            .map(|i| (i, a.steps[i].stamp_ns.saturating_sub(t0) as f64 * 1e-9)),
        largest_m: dist.iter().copied().fold(0.0, f64::max),
    }
}

impl CellParity {
    /// Successes on the simulated clock.
    pub fn simulated_successes(&self) -> usize {
        self.simulated.iter().filter(|t| t.success).count()
    }

    /// Successes live.
    pub fn live_successes(&self) -> usize {
        self.live.iter().filter(|t| t.success).count()
    }
}

/// The whole comparison.
#[derive(Clone, Debug, Serialize)]
pub struct Parity {
    /// The policy package.
    pub policy: PathBuf,
    /// The adapter package, if any.
    pub adapter: Option<PathBuf>,
    /// Evaluation seed.
    pub seed: u64,
    /// Trials per cell and side.
    pub trials: usize,
    /// Per cell.
    pub cells: Vec<CellParity>,
    /// Wall time of the simulated-clock side, s.
    pub simulated_wall_s: f64,
    /// Wall time of the live side, s.
    pub live_wall_s: f64,
    /// Why the live side stopped before its last trial, if it did.
    pub live_failure: Option<String>,
}

impl Parity {
    /// The table of both rates per cell, their 95 % intervals and the difference.
    pub fn table(&self) -> String {
        let mut t = String::new();
        let _ = writeln!(
            t,
            "| cell | object (x, y) | simulated clock | live | live − simulated |"
        );
        let _ = writeln!(t, "|---|---|---|---|---|");
        for c in &self.cells {
            let (s, l) = (c.simulated_successes(), c.live_successes());
            let _ = writeln!(
                t,
                "| {} | ({:+.3}, {:+.3}) | {} | {} | {} |",
                c.cell,
                c.xy[0],
                c.xy[1],
                rate(s, c.simulated.len()),
                rate(l, c.live.len()),
                if c.live.is_empty() {
                    "—".to_owned()
                } else {
                    format!("{:+}", l as i64 - s as i64)
                }
            );
        }
        t
    }

    /// The largest |live − simulated| successes over the cells that ran on both sides, with
    /// the same number of trials on each.
    pub fn largest_gap(&self) -> Option<usize> {
        self.cells
            .iter()
            .filter(|c| !c.live.is_empty() && c.live.len() == c.simulated.len())
            .map(|c| c.live_successes().abs_diff(c.simulated_successes()))
            .max()
    }
}

/// One line on the first trial's two paths at `cell`.
pub fn path_line(cell: usize, c: &PathComparison) -> String {
    let parted = match c.diverged_at {
        Some((step, t)) => format!(
            "part by more than {:.0} cm at step {step} ({t:.1} s in)",
            DIVERGED_M * 100.0
        ),
        None => format!("stay within {:.0} cm", DIVERGED_M * 100.0),
    };
    format!(
        "Cell {cell}, trial 0: the live and simulated-clock TCP paths {parted}; largest distance \
         {:.1} cm over {} steps.",
        c.largest_m * 100.0,
        c.steps
    )
}

/// `s/n` with its 95 % Wilson interval.
fn rate(s: usize, n: usize) -> String {
    match demo::report::summary::wilson_interval(s, n) {
        Some((lo, hi)) => format!("{s}/{n} ({:.0}–{:.0} %)", 100.0 * lo, 100.0 * hi),
        None => "—".to_owned(),
    }
}

/// What one side ran, per cell in the order of `--cells`.
struct Side {
    /// The trials of each cell.
    trials: Vec<Vec<Trial>>,
    /// Each cell's first trial as recorded.
    firsts: Vec<Option<Episode>>,
    /// Why the side stopped before its last trial, if it did.
    failure: Option<String>,
}

impl Side {
    /// Nothing run, for `cells` cells.
    fn empty(cells: usize) -> Self {
        Self {
            trials: (0..cells).map(|_| Vec::new()).collect(),
            firsts: (0..cells).map(|_| None).collect(),
            failure: None,
        }
    }
}

/// The simulated-clock side: `trials` rollouts per cell, each with its cell's trial seed.
fn simulated(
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
fn live(a: &ParityArgs, stop: &Arc<AtomicBool>) -> anyhow::Result<Side> {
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

/// Runs both sides and writes `parity.json` and `parity.md` into the output folder.
pub fn run(a: &ParityArgs, stop: &Arc<AtomicBool>) -> anyhow::Result<Parity> {
    let placements = grid_placements();
    for &c in &a.cells {
        anyhow::ensure!(c < placements.len(), "no grid cell {c} (0–29)");
    }
    anyhow::ensure!(
        a.episode_s.is_finite() && a.episode_s > 0.0,
        "--episode-s must be a positive number of seconds"
    );
    policy::runtime::init()?;
    let geometry = TaskGeometry::paper(TaskKind::PickPlace);
    let t = Instant::now();
    let sim = simulated(a, geometry, &mut |l| println!("{l}"))?;
    let simulated_wall_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let live = if a.simulated_only {
        Side::empty(a.cells.len())
    } else {
        live(a, stop)?
    };
    let parity = Parity {
        policy: a.policy.clone(),
        adapter: a.adapter.clone(),
        seed: a.seed,
        trials: a.trials,
        cells: a
            .cells
            .iter()
            .zip(sim.trials.into_iter().zip(live.trials))
            .zip(sim.firsts.iter().zip(&live.firsts))
            .map(|((&cell, (simulated, live)), firsts)| CellParity {
                cell,
                xy: [placements[cell].xy.x, placements[cell].xy.y],
                simulated,
                live,
                first_pair: match firsts {
                    (Some(s), Some(l)) => Some(compare_paths(l, s)),
                    _ => None,
                },
            })
            .collect(),
        simulated_wall_s,
        live_wall_s: t.elapsed().as_secs_f64(),
        live_failure: live.failure,
    };
    std::fs::create_dir_all(&a.out)?;
    let json = a.out.join("parity.json");
    std::fs::write(&json, serde_json::to_vec_pretty(&parity)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let md = a.out.join("parity.md");
    std::fs::write(&md, markdown(&parity)).with_context(|| format!("writing {}", md.display()))?;
    Ok(parity)
}

/// `parity.md`: what ran, the table, the largest gap.
pub fn markdown(p: &Parity) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Live against simulated clock\n");
    let _ = writeln!(
        m,
        "Policy `{}`{}, seed {}, {} trials per cell and side.\n",
        p.policy.display(),
        p.adapter
            .as_ref()
            .map(|a| format!(", adapter `{}`", a.display()))
            .unwrap_or_default(),
        p.seed,
        p.trials
    );
    m.push_str(&p.table());
    match p.largest_gap() {
        Some(g) => {
            let _ = writeln!(m, "\nLargest gap in successes per cell: {g}.");
        }
        None => {
            let _ = writeln!(m, "\nNo cell ran on both sides with equal trials.");
        }
    }
    for c in &p.cells {
        if let Some(cmp) = &c.first_pair {
            let _ = writeln!(m, "\n{}", path_line(c.cell, cmp));
        }
    }
    if let Some(why) = &p.live_failure {
        let _ = writeln!(m, "\nThe live side stopped early: {why}");
    }
    let _ = writeln!(
        m,
        "\nWall time: simulated clock {:.0} s, live {:.0} s.",
        p.simulated_wall_s, p.live_wall_s
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trials(successes: usize, n: usize) -> Vec<Trial> {
        (0..n)
            .map(|i| Trial {
                seed: i as u64,
                success: i < successes,
                duration_s: 10.0,
                chunks: 20,
            })
            .collect()
    }

    fn parity(cells: Vec<CellParity>) -> Parity {
        Parity {
            policy: "p".into(),
            adapter: None,
            seed: 1,
            trials: 10,
            cells,
            simulated_wall_s: 1.0,
            live_wall_s: 2.0,
            live_failure: None,
        }
    }

    #[test]
    fn the_gap_is_the_largest_difference_over_cells_run_on_both_sides() {
        let p = parity(vec![
            CellParity {
                cell: 3,
                xy: [0.0375, -0.8],
                simulated: trials(7, 10),
                live: trials(4, 10),
                first_pair: None,
            },
            CellParity {
                cell: 15,
                xy: [-0.075, -0.68],
                simulated: trials(6, 10),
                live: trials(8, 10),
                first_pair: None,
            },
            // Live stopped early here: not compared.
            CellParity {
                cell: 9,
                xy: [0.075, -0.76],
                simulated: trials(0, 10),
                live: trials(3, 3),
                first_pair: None,
            },
        ]);
        assert_eq!(p.largest_gap(), Some(3));
        let t = p.table();
        assert!(
            t.contains("| 3 | (+0.037, -0.800) | 7/10 (40–89 %) | 4/10 (17–69 %) | -3 |"),
            "{t}"
        );
        assert!(t.contains("| +2 |"), "{t}");
        let only_sim = parity(vec![CellParity {
            cell: 3,
            xy: [0.0, 0.0],
            simulated: trials(1, 2),
            live: Vec::new(),
            first_pair: None,
        }]);
        assert_eq!(only_sim.largest_gap(), None);
        assert!(only_sim.table().contains("| — | — |"));
        assert!(markdown(&only_sim).contains("No cell ran on both sides"));
    }
}
