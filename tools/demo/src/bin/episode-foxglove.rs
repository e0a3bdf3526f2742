//! Adds Foxglove's 3D channels (point clouds, TCP pose, executed and policy paths) to an
//! episode file (see `demo::foxglove`).

use clap::Parser;
use std::path::PathBuf;

/// Export an episode for Foxglove's 3D panel.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Episode file (MCAP) to read.
    episode: PathBuf,
    /// MCAP file to write.
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let ep = shm_types::episode::Episode::read(&a.episode)?;
    let c = demo::foxglove::export(&ep, &a.out)?;
    println!(
        "{}: {} point clouds, {} TCP poses, {} records",
        a.out.display(),
        c.clouds,
        c.poses,
        c.records
    );
    Ok(())
}
