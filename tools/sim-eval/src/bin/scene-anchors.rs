//! Record anchor rollouts of a base policy: successful uncorrected rollouts across the
//! evaluation grid (simulated clock, the inference server's own request path), as episode
//! files the trainer takes as FlowCorrect's anchors.

use clap::Parser;
use sim_eval::evaluation::PolicyTaskArgs;
use sim_eval::evaluation::correction::collect_anchors;
use std::path::PathBuf;
use tabletop::task::grid_placements;

/// Record successful uncorrected rollouts of a policy (FlowCorrect's anchors).
#[derive(Parser)]
struct Args {
    #[command(flatten)]
    policy: PolicyTaskArgs,
    /// Anchor rollouts to keep.
    #[arg(long, default_value_t = 15)]
    count: usize,
    /// Leave out the grid cells within 2 cm of this position (x y, m): the one being corrected.
    #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true)]
    exclude_near: Option<Vec<f64>>,
    /// Seed of the scenes and of inference's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let exclude: Vec<usize> = match &a.exclude_near {
        Some(v) if v.len() == 2 => grid_placements()
            .iter()
            .enumerate()
            .filter(|(_, p)| (p.xy.x - v[0]).hypot(p.xy.y - v[1]) < 0.02)
            .map(|(i, _)| i)
            .collect(),
        _ => Vec::new(),
    };
    let started = std::time::Instant::now();
    let mut source = a.policy.source()?;
    let got = collect_anchors(
        a.policy.geometry()?,
        &exclude,
        a.count,
        a.seed,
        &mut source,
        &a.out,
    )?;
    println!(
        "scene-anchors: {} anchor rollouts in {} ({:.1} s; cells left out: {exclude:?})",
        got.len(),
        a.out.display(),
        started.elapsed().as_secs_f64()
    );
    anyhow::ensure!(
        !got.is_empty(),
        "the policy succeeded nowhere on the grid: no anchors"
    );
    Ok(())
}
