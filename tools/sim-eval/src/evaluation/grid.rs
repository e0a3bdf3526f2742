//! The paper's grid evaluation: the 6 × 5 workspace positions, a number of trials at each with
//! different noise (camera noise and x0 draw from a seed per cell and trial), success per cell.

use super::chunk_source::ChunkSource;
use super::recording::record_rollout;
use super::rollout::{RolloutConfig, RolloutResult, run_rollout};
use crate::sim_world::{WorldConfig, sub_seed};
use rt_loop::command_stats::CommandStats;
use rt_loop::control_core::CoreConfig;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;
use tabletop::task::{Placement, TaskGeometry, grid_placements};

/// Rows (along y) and columns (along x) of the grid.
pub const GRID_ROWS: usize = 6;
/// Columns of the grid.
pub const GRID_COLS: usize = 5;

/// The seed of trial `trial` at cell `cell` under evaluation seed `seed`.
pub fn trial_seed(seed: u64, cell: usize, trial: usize) -> u64 {
    sub_seed(seed, 1_000 + (cell as u64) * 1_000 + trial as u64)
}

/// The world of one trial.
pub fn trial_world(geometry: TaskGeometry, placement: Placement, seed: u64) -> WorldConfig {
    WorldConfig::new(geometry, placement, seed)
}

/// One cell's result.
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// Where the object started.
    pub placement: Placement,
    /// Successful trials.
    pub successes: usize,
    /// Trials run.
    pub trials: usize,
    /// Each trial's result.
    pub runs: Vec<RolloutResult>,
}

impl CellResult {
    /// How rt-loop's commands followed the corrected target over all trials (cycles and
    /// clamps summed, the largest distance of any).
    pub fn command(&self) -> CommandStats {
        let mut all = CommandStats::default();
        for r in &self.runs {
            all.absorb(&r.command);
        }
        all
    }
}

/// The whole grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridResult {
    /// Cells row by row (6 rows along y, 5 columns along x), as [`grid_placements`].
    pub cells: Vec<CellResult>,
    /// Simulated time of all trials, s.
    pub simulated_s: f64,
    /// Wall time, s.
    pub wall_s: f64,
}

impl GridResult {
    /// Successes over all cells.
    pub fn successes(&self) -> usize {
        self.cells.iter().map(|c| c.successes).sum()
    }

    /// Trials over all cells.
    pub fn trials(&self) -> usize {
        self.cells.iter().map(|c| c.trials).sum()
    }

    /// How the failed trials failed: each judgement or stop reason with its count, most
    /// frequent first; where the object was never held, why the last grasp failed.
    pub fn failure_reasons(&self) -> Vec<(String, usize)> {
        let mut out: Vec<(String, usize)> = Vec::new();
        for r in self.cells.iter().flat_map(|c| c.runs.iter()) {
            if r.success() {
                continue;
            }
            let why = r.failure();
            match out.iter_mut().find(|(w, _)| *w == why) {
                Some((_, n)) => *n += 1,
                None => out.push((why, 1)),
            }
        }
        out.sort_by_key(|b| std::cmp::Reverse(b.1));
        out
    }

    /// Simulated seconds per wall second.
    pub fn speed(&self) -> f64 {
        self.simulated_s / self.wall_s.max(1e-9)
    }

    /// The grid as text: one row per y position, successes per cell as `k/n` (a part of the
    /// grid: one line per cell).
    pub fn table(&self) -> String {
        let mut s = String::new();
        if self.cells.len() != GRID_ROWS * GRID_COLS {
            for c in &self.cells {
                let _ = writeln!(
                    s,
                    "({:+.3}, {:+.3}) {}/{}",
                    c.placement.xy.x, c.placement.xy.y, c.successes, c.trials
                );
            }
            return s;
        }
        let _ = write!(s, "{:>9}", "y \\ x");
        for c in self.cells.iter().take(GRID_COLS) {
            let _ = write!(s, "{:>8.3}", c.placement.xy.x);
        }
        s.push('\n');
        for row in self.cells.chunks(GRID_COLS) {
            let _ = write!(s, "{:>9.3}", row[0].placement.xy.y);
            for c in row {
                let _ = write!(s, "{:>8}", format!("{}/{}", c.successes, c.trials));
            }
            s.push('\n');
        }
        s
    }
}

/// Runs `trials` rollouts at one placement with the core `opts` gives (rt-loop's defaults in
/// `GridOptions::default()`); with a recording folder each one is written there as an episode
/// file named after the cell and trial. `opts.cells` is not consulted.
pub fn evaluate_cell(
    geometry: TaskGeometry,
    placement: Placement,
    cell: usize,
    trials: usize,
    seed: u64,
    source: &mut dyn ChunkSource,
    opts: &GridOptions,
) -> anyhow::Result<CellResult> {
    let mut runs = Vec::with_capacity(trials);
    for t in 0..trials {
        let world = trial_world(geometry, placement, trial_seed(seed, cell, t));
        let mut cfg = RolloutConfig::new(world);
        cfg.core = opts.core;
        let run = match &opts.record {
            Some(dir) => {
                let path = dir.join(format!("cell{cell:02}-trial{t:02}.mcap"));
                record_rollout(&cfg, source, None, &path, 0, 0, &[format!("cell={cell}")])?.0
            }
            None => run_rollout(&cfg, source, None, None)?,
        };
        runs.push(run);
    }
    Ok(CellResult {
        placement,
        successes: runs.iter().filter(|r| r.success()).count(),
        trials,
        runs,
    })
}

/// What [`evaluate_grid`] runs besides the grid itself.
#[derive(Clone, Debug, Default)]
pub struct GridOptions {
    /// Only these cells (indices into [`grid_placements`]); empty: all 30.
    pub cells: Vec<usize>,
    /// Record every trial as an episode file in this folder.
    pub record: Option<PathBuf>,
    /// rt-loop's core parameters for every rollout (its defaults unless set: the same file
    /// sections a robot's `rt-loop.toml` gives).
    pub core: CoreConfig,
}

impl GridOptions {
    /// Whether cell `i` is to be run.
    pub fn includes(&self, i: usize) -> bool {
        self.cells.is_empty() || self.cells.contains(&i)
    }
}

/// Runs the 6 × 5 grid (or the cells `opts` names), `trials` per cell; `progress` is told
/// about each finished cell.
pub fn evaluate_grid(
    geometry: TaskGeometry,
    trials: usize,
    seed: u64,
    source: &mut dyn ChunkSource,
    opts: &GridOptions,
    progress: &mut dyn FnMut(usize, &CellResult),
) -> anyhow::Result<GridResult> {
    let start = Instant::now();
    let mut cells = Vec::with_capacity(GRID_ROWS * GRID_COLS);
    if let Some(dir) = &opts.record {
        std::fs::create_dir_all(dir)?;
    }
    for (i, p) in grid_placements().into_iter().enumerate() {
        if !opts.includes(i) {
            continue;
        }
        let c = evaluate_cell(geometry, p, i, trials, seed, source, opts)?;
        progress(i, &c);
        cells.push(c);
    }
    let simulated_s = cells
        .iter()
        .flat_map(|c| c.runs.iter())
        .map(|r| r.duration_ns as f64 * 1e-9)
        .sum();
    Ok(GridResult {
        cells,
        simulated_s,
        wall_s: start.elapsed().as_secs_f64(),
    })
}
