//! Record scripted expert demonstrations of the tabletop tasks as episode files.

use clap::Parser;
use sim_eval::cli::SceneDemosArgs;
use sim_eval::sim_world::record_spread_demonstrations;
use tabletop::expert::{Pace, Variety};
use tabletop::task::{Spread, TaskGeometry, TaskKind};

fn main() -> anyhow::Result<()> {
    let args = SceneDemosArgs::parse();
    let tasks: Vec<TaskKind> = if args.task == "all" {
        TaskKind::ALL.to_vec()
    } else {
        vec![
            TaskKind::from_name(&args.task)
                .ok_or_else(|| anyhow::anyhow!("unknown task {:?}", args.task))?,
        ]
    };
    let spread = Spread::from_name(&args.spread)
        .ok_or_else(|| anyhow::anyhow!("unknown spread {:?}", args.spread))?;
    let variety = Variety::from_name(&args.variety)
        .ok_or_else(|| anyhow::anyhow!("unknown variety {:?}", args.variety))?;
    let pace = Pace::from_name(&args.pace)
        .ok_or_else(|| anyhow::anyhow!("unknown pace {:?}", args.pace))?;
    for kind in tasks {
        let dir = args.out.join(kind.name());
        let files = record_spread_demonstrations(
            TaskGeometry::paper(kind),
            args.count,
            args.seed,
            spread,
            variety,
            pace,
            &dir,
        )?;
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
