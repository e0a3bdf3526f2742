//! Benchmark: simulated seconds per wall second for one task episode, with point clouds on
//! (and, as the baseline in the same run, with the camera off).

use clap::Parser;
use sim_eval::sim_world::{WorldConfig, run_expert};
use std::time::Instant;
use tabletop::task::{Placement, TaskGeometry, TaskKind};

/// Simulated-clock speed of expert episodes.
#[derive(Parser)]
struct Args {
    /// Task: pick-place, pouring, cup-upright, insertion, or all.
    #[arg(long, default_value = "all")]
    task: String,
    /// Episodes per measurement.
    #[arg(long, default_value_t = 5)]
    episodes: u64,
}

fn measure(kind: TaskKind, episodes: u64, camera: bool) -> anyhow::Result<(f64, f64)> {
    let (mut sim, mut points) = (0.0, 0.0);
    let start = Instant::now();
    for e in 0..episodes {
        let mut cfg = WorldConfig::new(TaskGeometry::paper(kind), Placement::at(0.02, -0.68), e);
        cfg.camera_on = camera;
        let run = run_expert(cfg, None, None)?;
        anyhow::ensure!(
            run.judgement.success,
            "{}: expert failed: {}",
            kind.name(),
            run.judgement.reason
        );
        sim += run.duration_ns as f64 * 1e-9;
        points += run.observations as f64;
    }
    Ok((sim / start.elapsed().as_secs_f64(), points))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let tasks: Vec<TaskKind> = if args.task == "all" {
        TaskKind::ALL.to_vec()
    } else {
        vec![
            TaskKind::from_name(&args.task)
                .ok_or_else(|| anyhow::anyhow!("unknown task {:?}", args.task))?,
        ]
    };
    println!(
        "{:<12} {:>22} {:>22} {:>8}",
        "task", "sim s/wall s (camera)", "sim s/wall s (no cam)", "ratio"
    );
    for kind in tasks {
        let (with, frames) = measure(kind, args.episodes, true)?;
        let (without, _) = measure(kind, args.episodes, false)?;
        println!(
            "{:<12} {:>22.1} {:>22.1} {:>8.2}   ({} frames at 10 Hz)",
            kind.name(),
            with,
            without,
            with / without,
            frames
        );
    }
    Ok(())
}
