//! The UR10 controller simulator: RTDE on 30004, script ports 30002/30003, dashboard 29999
//! (see `ur_sim`). Loopback by default.

use std::net::IpAddr;

use clap::Parser;
use ur_sim::{ServerConfig, UrSimServer};

/// Simulated UR10 (CB3, 3.15) controller.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Added to every standard port (30004, 30002, 30003, 29999), so several can run at once.
    #[arg(long, default_value_t = 0)]
    port_offset: u16,
    /// Start powered off (power on and brake release through the dashboard).
    #[arg(long)]
    powered_off: bool,
    /// Seconds after a protective stop before the dashboard may unlock it.
    #[arg(long, default_value_t = 5.0)]
    unlock_delay: f64,
    /// Start with the TCP at this pose (x y z rx ry rz: m and rotation vector, base frame),
    /// the joint solution nearest the default start.
    #[arg(long, num_args = 6, allow_negative_numbers = true, value_names = ["X", "Y", "Z", "RX", "RY", "RZ"])]
    home_tcp: Option<Vec<f64>>,
    /// Lock the simulator's memory (mlockall), as a real-time controller's is: its 125 Hz
    /// stream then never waits on a page fault (for example after the OS dropped its caches).
    #[arg(long)]
    lock_memory: bool,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if a.lock_memory {
        let report = rt_loop::rt_setup::apply(&rt_loop::rt_setup::RtConfig {
            priority: 0,
            cpu: -1,
            lock_memory: true,
            prefault_stack_kib: 0,
        });
        for line in report.lines() {
            eprintln!("ur-sim: {line}");
        }
    }
    let mut cfg = ServerConfig::with_port_offset(a.bind, a.port_offset);
    cfg.sim.arm.start_running = !a.powered_off;
    cfg.sim.protective_unlock_delay_s = a.unlock_delay;
    if let Some(p) = &a.home_tcp {
        let pose: [f64; 6] = std::array::from_fn(|i| p[i]);
        cfg.sim.arm.initial_q = ur_sim::kinematics::inverse_near(&pose, &cfg.sim.arm.initial_q)
            .ok_or_else(|| {
                anyhow::anyhow!("--home-tcp {pose:?} has no inverse-kinematics solution")
            })?;
    }
    let server = UrSimServer::start(cfg)?;
    let ad = server.addrs();
    println!(
        "ur-sim: rtde {} primary {} secondary {} dashboard {}",
        ad.rtde, ad.primary, ad.secondary, ad.dashboard
    );
    let (tx, rx) = std::sync::mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })?;
    let _ = rx.recv();
    drop(server);
    Ok(())
}
