//! rt-loop connects to the robot last: the servo program's watchdog (12 cycles, 96 ms) stops it
//! unless the loop writes soon after the handshake, and opening the iceoryx2 services can take
//! longer than that on a loaded machine. `run_with_link` therefore calls its `connect` only
//! once the services and the nudge socket are open.

use rt_loop::app::run_with_link;
use rt_loop::config::LoopConfig;
use rt_loop::rtde_link::RtdeLink;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[test]
fn the_robot_is_connected_after_the_services_and_the_nudge_socket() {
    let free = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = free.local_addr().unwrap();
    drop(free);
    let mut config = LoopConfig::default();
    config.nudge_input.listen = addr;
    config.services.prefix = format!("setup-order-{}", std::process::id());
    let mut seen = None;
    let err = run_with_link::<RtdeLink>(
        &config,
        || {
            // The nudge socket is bound by now: a second bind of its address fails.
            seen = Some(UdpSocket::bind(addr).map(|_| ()).map_err(|e| e.kind()));
            anyhow::bail!("no robot in this test")
        },
        1,
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap_err();
    assert!(err.to_string().contains("no robot in this test"), "{err}");
    assert_eq!(seen, Some(Err(std::io::ErrorKind::AddrInUse)));
}
