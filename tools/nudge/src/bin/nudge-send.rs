//! Scripted nudge sender: plays segments of device motion to rt-loop's nudge port, e.g.
//! `nudge-send --step 0.5 --step 2,button,dy=0.03 --step 1`.

use std::net::SocketAddr;

use clap::Parser;
use nudge::script::{duration_s, parse_segment, play};
use nudge::{DeviceState, NudgeSender};

/// Send a scripted nudge to rt-loop over UDP.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// rt-loop's nudge address.
    #[arg(long, default_value = rt_loop::nudge_input::DEFAULT_NUDGE_ADDR)]
    to: SocketAddr,
    /// Packets per second.
    #[arg(long, default_value_t = 60.0)]
    rate_hz: f64,
    /// A segment: `DURATION_S[,button][,dx=M][,dy=M][,dz=M][,rx=RAD][,ry=RAD][,rz=RAD][,grip=0..1]`
    /// (displacement and rotation from the start, reached at the segment's end). Repeat it.
    #[arg(long = "step", required = true, value_parser = parse_segment)]
    steps: Vec<nudge::script::Segment>,
    /// Sign every packet with the key in this file (rt-loop's `[nudge_input] key_file`).
    #[arg(long)]
    key_file: Option<std::path::PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if !(cli.rate_hz.is_finite() && cli.rate_hz >= 1.0) {
        anyhow::bail!("--rate-hz must be at least 1");
    }
    let mut sender = NudgeSender::open(cli.to, cli.key_file.as_deref())?;
    eprintln!(
        "nudge-send: {:.2} s script to {} at {} Hz",
        duration_s(&cli.steps),
        cli.to,
        cli.rate_hz
    );
    let sent = play(
        &mut sender,
        &cli.steps,
        &DeviceState::default(),
        cli.rate_hz,
    )?;
    eprintln!("nudge-send: {sent} packets sent");
    Ok(())
}
