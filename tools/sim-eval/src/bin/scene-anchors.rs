//! Record anchor rollouts of a base policy: successful uncorrected rollouts across the
//! evaluation grid (simulated clock, the inference server's own request path), as episode
//! files the trainer takes as FlowCorrect's anchors.

use clap::Parser;
use sim_eval::cli::SceneAnchorsArgs;
use sim_eval::evaluation::correction::collect_anchors;
use tabletop::task::grid_placements;

fn main() -> anyhow::Result<()> {
    let a = SceneAnchorsArgs::parse();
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
