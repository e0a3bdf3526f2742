//! Closed-loop grid evaluation on the simulated clock: a policy package (optionally with an
//! adapter package), or the scripted expert, run through rt-loop's control core on the 6 × 5
//! workspace grid; prints successes per cell, the total, wall time and simulated speed.

use clap::Parser;
use sim_eval::evaluation::chunk_source::ChunkSource;
use sim_eval::evaluation::{
    CellResult, ExpertChunkSource, GridOptions, PolicyChunkSource, evaluate_grid,
};
use std::path::PathBuf;
use tabletop::expert::Style;
use tabletop::task::{TaskGeometry, TaskKind, grid_placements};

/// Evaluate a policy closed loop on the 6 × 5 grid.
#[derive(Parser)]
struct Args {
    /// Policy package folder (without it, the scripted expert drives: a baseline).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Adapter package folder.
    #[arg(long)]
    adapter: Option<PathBuf>,
    /// Task name.
    #[arg(long, default_value = "pick-place")]
    task: String,
    /// Trials per cell.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Evaluation seed (each cell and trial draws its own from it).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only these cells (comma-separated indices 0–29, row by row).
    #[arg(long, value_delimiter = ',')]
    cells: Vec<usize>,
    /// Record every trial as an episode file in this folder (see `episode-table`).
    #[arg(long)]
    record: Option<PathBuf>,
    /// ONNX Runtime intra-op threads per session.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Seam guidance, as the inference process takes it.
    #[command(flatten)]
    seam: inference::seam::SeamArgs,
    /// Pace the chunk clock to this fraction of the envelope's speeds (rt-loop's
    /// `[schedule] pace_fraction`; 0: the rows on the wall clock, the default).
    #[arg(long, default_value_t = 0.0)]
    pace: f64,
}

/// One cell's line: successes, the envelope's clamps and the command's largest distance from
/// the corrected target over its trials.
fn print_cell(i: usize, c: &CellResult) {
    eprintln!(
        "cell {:2} ({:+.3}, {:+.3}): {}/{}  (envelope clamped {:.2} % of cycles, largest distance from the target {:.2} mm)",
        i,
        c.placement.xy.x,
        c.placement.xy.y,
        c.successes,
        c.trials,
        100.0 * c.command().clamped_share(),
        1e3 * c.command().max_deviation_m
    );
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let kind =
        TaskKind::from_name(&a.task).ok_or_else(|| anyhow::anyhow!("unknown task {:?}", a.task))?;
    let geometry = TaskGeometry::paper(kind);
    let mut core = rt_loop::control_core::CoreConfig::default();
    core.schedule.pace_fraction = a.pace;
    core.validate()
        .map_err(|e| anyhow::anyhow!("--pace: {e}"))?;
    let opts = GridOptions {
        cells: a.cells.clone(),
        record: a.record.clone(),
        core,
    };
    let mut progress = print_cell;
    let result = match &a.policy {
        Some(p) => {
            let mut src = PolicyChunkSource::load(p, a.adapter.as_deref(), a.threads)?
                .with_seam(a.seam.config());
            evaluate_grid(geometry, a.trials, a.seed, &mut src, &opts, &mut progress)?
        }
        None => {
            anyhow::ensure!(a.adapter.is_none(), "--adapter needs --policy");
            // The expert is planned per placement: one source per cell.
            let mut cells = Vec::new();
            let start = std::time::Instant::now();
            let mut sim = 0.0;
            for (i, p) in grid_placements().into_iter().enumerate() {
                if !opts.includes(i) {
                    continue;
                }
                let mut src = ExpertChunkSource::new(&geometry, &p, &Style::nominal());
                let c = sim_eval::evaluation::evaluate_cell(
                    geometry,
                    p,
                    i,
                    a.trials,
                    a.seed,
                    &mut src as &mut dyn ChunkSource,
                    &opts,
                )?;
                sim += c
                    .runs
                    .iter()
                    .map(|r| r.duration_ns as f64 * 1e-9)
                    .sum::<f64>();
                progress(i, &c);
                cells.push(c);
            }
            sim_eval::evaluation::GridResult {
                cells,
                simulated_s: sim,
                wall_s: start.elapsed().as_secs_f64(),
            }
        }
    };
    println!(
        "task {} trials/cell {} seed {}",
        kind.name(),
        a.trials,
        a.seed
    );
    print!("{}", result.table());
    println!(
        "total {}/{} ({:.0} %)",
        result.successes(),
        result.trials(),
        100.0 * result.successes() as f64 / result.trials().max(1) as f64
    );
    for (why, n) in result.failure_reasons() {
        println!("failed {n:>3}: {why}");
    }
    println!(
        "wall {:.1} s, simulated {:.1} s, {:.0}x real time",
        result.wall_s,
        result.simulated_s,
        result.speed()
    );
    Ok(())
}
