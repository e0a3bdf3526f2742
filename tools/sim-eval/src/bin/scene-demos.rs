//! Record scripted expert demonstrations of the tabletop tasks as episode files.

use clap::Parser;
use sim_eval::sim_world::record_demonstrations;
use std::path::PathBuf;
use tabletop::task::{TaskGeometry, TaskKind};

/// Record expert demonstrations (simulated clock) in the episode format.
#[derive(Parser)]
struct Args {
    /// Task: pick-place, pouring, cup-upright, insertion, or all.
    #[arg(long, default_value = "all")]
    task: String,
    /// Demonstrations per task.
    #[arg(long, default_value_t = 8)]
    count: usize,
    /// Seed (placements, the expert's variety, camera noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder (one sub-folder per task).
    #[arg(long, default_value = "data/demos")]
    out: PathBuf,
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
    for kind in tasks {
        let dir = args.out.join(kind.name());
        let files = record_demonstrations(TaskGeometry::paper(kind), args.count, args.seed, &dir)?;
        println!(
            "{}: {} demonstrations in {}",
            kind.name(),
            files.len(),
            dir.display()
        );
        if files.len() < args.count {
            anyhow::bail!(
                "{}: the expert failed too often ({} of {})",
                kind.name(),
                files.len(),
                args.count
            );
        }
    }
    Ok(())
}
