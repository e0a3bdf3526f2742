//! The `ur-sim` command line (in the library, so that whoever starts the simulator can check
//! the command line it builds against it).

use std::net::IpAddr;

/// Simulated UR10 (CB3, 3.15) controller.
#[derive(Debug, clap::Parser)]
#[command(version, about)]
pub struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Added to every standard port (30004, 30002, 30003, 29999), so several can run at once.
    #[arg(long, default_value_t = 0)]
    pub port_offset: u16,
    /// Start powered off (power on and brake release through the dashboard).
    #[arg(long)]
    pub powered_off: bool,
    /// Seconds after a protective stop before the dashboard may unlock it.
    #[arg(long, default_value_t = 5.0)]
    pub unlock_delay: f64,
    /// Start with the TCP at this pose (x y z rx ry rz: m and rotation vector, base frame),
    /// the joint solution nearest the default start.
    #[arg(long, num_args = 6, allow_negative_numbers = true, value_names = ["X", "Y", "Z", "RX", "RY", "RZ"])]
    pub home_tcp: Option<Vec<f64>>,
    /// Lock the simulator's memory (mlockall), as a real-time controller's is: its 125 Hz
    /// stream then never waits on a page fault (for example after the OS dropped its caches).
    #[arg(long)]
    pub lock_memory: bool,
    /// The controller's clock rate against the host's, ppm (a real controller's crystal is
    /// some tens of ppm off; a client on its own timer then drifts against its cycle).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub clock_ppm: f64,
    /// Write every controller cycle (measured TCP pose, modes) to this new file, for fault
    /// tests and analysis (the format is `ur_sim::trace`'s).
    #[arg(long, value_name = "FILE")]
    pub trace: Option<std::path::PathBuf>,
}
