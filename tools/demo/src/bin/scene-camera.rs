//! The scene and its depth camera in the real-time stack: follows `robot_state`, publishes
//! `point_cloud`.

use clap::Parser;
use demo::scene_service::serve;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tabletop::camera::CameraConfig;
use tabletop::live::LiveScene;
use tabletop::task::{Placement, TaskGeometry, TaskKind};

/// Publish the tabletop's point clouds, following the robot.
#[derive(Parser)]
struct Args {
    /// Task: pick-place, pouring, cup-upright, insertion.
    #[arg(long, default_value = "pick-place")]
    task: String,
    /// Object position x, y in the base frame, m.
    #[arg(long, num_args = 2, allow_negative_numbers = true, default_values_t = [0.0, -0.70])]
    at: Vec<f64>,
    /// Use the pouring task's short cup.
    #[arg(long)]
    short_cup: bool,
    /// Publication rate, Hz (10–30).
    #[arg(long, default_value_t = 15.0)]
    rate: f64,
    /// iceoryx2 service prefix (the one the rest of the stack runs under).
    #[arg(long, visible_alias = "prefix", default_value = "")]
    service_prefix: String,
    /// Seed of the camera noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let kind = TaskKind::from_name(&args.task)
        .ok_or_else(|| anyhow::anyhow!("unknown task {:?}", args.task))?;
    let mut g = TaskGeometry::paper(kind);
    if args.short_cup {
        g = g.with_short_cup();
    }
    let live = LiveScene::new(
        g,
        Placement::at(args.at[0], args.at[1]),
        CameraConfig::default(),
        args.rate,
        args.seed,
    );
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))?;
    let n = serve(live, &args.service_prefix, &stop)?;
    println!("published {n} point clouds");
    Ok(())
}
