//! The UR10 controller simulator: RTDE on 30004, script ports 30002/30003, dashboard 29999
//! (see `ur_sim`). Loopback by default.

use clap::Parser;
use ur_sim::cli::Args;
use ur_sim::{ServerConfig, UrSimServer};

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if a.lock_memory {
        let report = rt_loop::rt_setup::apply(&rt_loop::rt_setup::RtConfig {
            priority: 0,
            cpu: -1,
            lock_memory: true,
            prefault_stack_kib: 0,
            ..Default::default()
        });
        for line in report.lines() {
            eprintln!("ur-sim: {line}");
        }
    }
    let mut cfg = ServerConfig::with_port_offset(a.bind, a.port_offset);
    cfg.sim.arm.start_running = !a.powered_off;
    cfg.sim.protective_unlock_delay_s = a.unlock_delay;
    cfg.trace = a.trace.clone();
    cfg.clock_ppm = a.clock_ppm;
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
