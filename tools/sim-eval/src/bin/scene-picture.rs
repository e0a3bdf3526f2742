//! Draw one scene's point cloud (what the policy sees) and the expert's path as a PNG.

use clap::Parser;
use sim_eval::sim_world::{SimWorld, WorldConfig, run_expert};
use std::path::PathBuf;
use tabletop::picture::{PictureInput, draw};
use tabletop::task::{Placement, TaskGeometry, TaskKind};

/// Render a scene's first point cloud with the expert's path over it.
#[derive(Parser)]
struct Args {
    /// Task: pick-place, pouring, cup-upright, insertion.
    #[arg(long, default_value = "pick-place")]
    task: String,
    /// Object position x, y in the base frame, m (default: the workspace centre).
    #[arg(long, num_args = 2, allow_negative_numbers = true, default_values_t = [0.0, -0.70])]
    at: Vec<f64>,
    /// Seed (camera noise, the expert's variety).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "scene.png")]
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let kind = TaskKind::from_name(&args.task)
        .ok_or_else(|| anyhow::anyhow!("unknown task {:?}", args.task))?;
    let cfg = WorldConfig::new(
        TaskGeometry::paper(kind),
        Placement::at(args.at[0], args.at[1]),
        args.seed,
    );
    let world = SimWorld::new(cfg);
    let run = run_expert(cfg, None, None)?;
    let title = format!(
        "{} at ({:.3}, {:.3}): {}",
        kind.name(),
        args.at[0],
        args.at[1],
        run.judgement.reason
    );
    draw(
        &PictureInput {
            title: &title,
            points: world.point_cloud().valid(),
            path: &run.path,
        },
        &args.out,
    )?;
    println!(
        "{} points, {} path samples -> {}",
        world.point_cloud().count,
        run.path.len(),
        args.out.display()
    );
    Ok(())
}
