//! The `nudge-keyboard` command line (in the library, so that whoever starts the tool can
//! check the command line it builds against it).

use std::net::SocketAddr;

/// Nudge rt-loop from the keyboard.
#[derive(Debug, clap::Parser)]
#[command(version)]
pub struct KeyboardArgs {
    /// rt-loop's nudge address.
    #[arg(long, default_value = rt_loop::nudge_input::DEFAULT_NUDGE_ADDR)]
    pub to: SocketAddr,
    /// Packets per second.
    #[arg(long, default_value_t = 60.0)]
    pub rate_hz: f64,
    /// Translation per key press, mm.
    #[arg(long, default_value_t = 5.0)]
    pub step_mm: f64,
    /// Rotation per key press, degrees.
    #[arg(long, default_value_t = 2.0)]
    pub step_deg: f64,
    /// Sign every packet with the key in this file (rt-loop's `[nudge_input] key_file`).
    #[arg(long)]
    pub key_file: Option<std::path::PathBuf>,
}
