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
//!
//! - [`report`]: the results per cell, the table, `parity.md`.
//! - [`sides`]: the two sides, run.

mod report;
mod sides;

pub use report::{
    CellParity, DIVERGED_M, Parity, PathComparison, Trial, compare_paths, markdown, path_line,
};

use anyhow::Context;
use sides::{Side, live, simulated};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;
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
    #[arg(long, value_delimiter = ',', default_value = "28,11")]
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
