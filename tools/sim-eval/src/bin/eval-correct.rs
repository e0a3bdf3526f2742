//! The FlowCorrect experiment in simulation: evaluate the base policy on the 6 × 5 grid, pick
//! a failing cell (or take `--cell`), record teacher-corrected rollouts there and anchors
//! elsewhere, train an adapter with the trainer's FlowCorrect library, and evaluate the cell
//! and the grid again with the adapter; prints both grids and the cells lost or gained.

use clap::Parser;
use policy::package::AdapterPackage;
use policy::runner::Adapter;
use sim_eval::evaluation::correction::{collect, correct_args, train};
use sim_eval::evaluation::{CellResult, GridOptions, PolicyTaskArgs, evaluate_cell, evaluate_grid};
use std::path::PathBuf;
use tabletop::task::grid_placements;
use tabletop::teacher::TeacherConfig;

/// Correct a failing grid cell with FlowCorrect and re-evaluate.
#[derive(Parser)]
struct Args {
    #[command(flatten)]
    policy: PolicyTaskArgs,
    /// Trials per cell.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// The cell to correct (default: the first cell with the fewest base successes).
    #[arg(long)]
    cell: Option<usize>,
    /// Corrected rollouts to record.
    #[arg(long, default_value_t = 8)]
    corrections: usize,
    /// Anchor rollouts to record.
    #[arg(long, default_value_t = 15)]
    anchors: usize,
    /// Evaluation seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the episodes and the adapter package.
    #[arg(long, default_value = "data/eval-correct")]
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let g = a.policy.geometry()?;
    let mut src = a.policy.source()?;
    let mut quiet = |_: usize, _: &CellResult| {};
    let opts = GridOptions::default();
    let base = evaluate_grid(g, a.trials, a.seed, &mut src, &opts, &mut quiet)?;
    println!("base policy:\n{}", base.table());
    let cell = a.cell.unwrap_or_else(|| {
        (0..base.cells.len())
            .min_by_key(|&i| base.cells[i].successes)
            .unwrap_or(0)
    });
    let place = grid_placements()[cell];
    println!(
        "correcting cell {cell} ({:+.3}, {:+.3}): base {}/{}",
        place.xy.x, place.xy.y, base.cells[cell].successes, a.trials
    );
    let episodes = a.out.join("episodes");
    let got = collect(
        g,
        cell,
        a.corrections,
        a.anchors,
        a.seed,
        TeacherConfig::default(),
        &mut src,
        &episodes,
    )?;
    let rescued = got.corrected.iter().filter(|(r, _)| r.success()).count();
    println!(
        "recorded {} corrected rollouts ({rescued} succeeded with the teacher), {} anchors",
        got.corrected.len(),
        got.anchors.len()
    );
    let adapter_dir = a.out.join("adapter");
    let args = correct_args(&episodes, &a.policy.policy, &adapter_dir)?;
    let summary = train(&args, src.runner_mut())?;
    println!(
        "FlowCorrect: {} corrections, {} anchors, {} gate negatives, {:.1} s",
        summary.counts.0, summary.counts.1, summary.counts.2, summary.train_seconds
    );
    let pkg = AdapterPackage::load(&adapter_dir)?;
    let adapter = Adapter::new(&pkg, src.runner().dims(), 1)?;
    src.swap_adapter(Some(adapter));
    let fixed = evaluate_cell(g, place, cell, a.trials, a.seed, &mut src, &opts)?;
    println!(
        "cell {cell}: base {}/{} -> adapted {}/{}",
        base.cells[cell].successes, a.trials, fixed.successes, a.trials
    );
    let after = evaluate_grid(
        g,
        a.trials,
        a.seed,
        &mut src,
        &GridOptions::default(),
        &mut quiet,
    )?;
    println!("with the adapter:\n{}", after.table());
    let lost: Vec<usize> = (0..base.cells.len())
        .filter(|&i| base.cells[i].successes > 0 && after.cells[i].successes == 0)
        .collect();
    println!(
        "total base {}/{}, adapted {}/{}; positions the base solved and the adapter lost: {lost:?}",
        base.successes(),
        base.trials(),
        after.successes(),
        after.trials()
    );
    Ok(())
}
