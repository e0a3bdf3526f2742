//! How rt-loop's run starts and ends around the loop. It connects to the robot last: the
//! servo program's watchdog (12 cycles, 96 ms) stops it unless the loop writes soon after the
//! handshake, and opening the iceoryx2 services can take longer than that on a loaded machine. `run_with_link` therefore calls its `connect` only
//! once the services and the nudge socket are open. A panic in the loop body ends the run
//! (the recording finished, not waited on forever).

use rt_loop::app::{RunOptions, run_with_link};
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
        RunOptions {
            episode: 1,
            ..RunOptions::default()
        },
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap_err();
    assert!(err.to_string().contains("no robot in this test"), "{err}");
    assert_eq!(seen, Some(Err(std::io::ErrorKind::AddrInUse)));
}

/// A robot that answers with its state and panics after `cycles` polls (to rt-loop, a bug in
/// its loop body).
struct PanickingLink {
    polls: u32,
    cycles: u32,
}

impl rt_loop::robot_link::RobotLink for PanickingLink {
    fn poll_state(
        &mut self,
        out: &mut shm_types::rt_to_inference::RobotState,
    ) -> Result<bool, rt_loop::robot_link::LinkError> {
        self.polls += 1;
        assert!(self.polls < self.cycles, "injected panic in the loop body");
        out.header.stamp_ns = shm_types::clock::monotonic_now_ns();
        out.tcp_pose = [0.0, -0.6, 0.3, 0.0, std::f64::consts::PI, 0.0];
        out.target_tcp_pose = out.tcp_pose;
        out.robot_mode = 7;
        out.safety_mode = 1;
        out.runtime_state = 1;
        Ok(true)
    }

    fn send(
        &mut self,
        _: &rt_loop::control_core::Command,
    ) -> Result<(), rt_loop::robot_link::LinkError> {
        Ok(())
    }
}

#[test]
fn a_panic_in_the_loop_ends_rt_loop_and_keeps_its_recording() {
    let tmp = tempfile::Builder::new()
        .prefix("fc-rt-panic-")
        .tempdir()
        .unwrap();
    let dir = tmp.path().to_path_buf();
    let mut config = LoopConfig::default();
    config.nudge_input.listen = "127.0.0.1:0".parse().unwrap();
    config.services.prefix = format!(
        "panic-{}-{}",
        std::process::id(),
        shm_types::clock::monotonic_now_ns()
    );
    config.recorder.directory = dir.clone();
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let runner = std::thread::Builder::new()
        .name("loop-runner".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_with_link(
                    &config,
                    || {
                        Ok(PanickingLink {
                            polls: 0,
                            cycles: 200,
                        })
                    },
                    RunOptions {
                        episode: 1,
                        ..RunOptions::default()
                    },
                    Arc::new(AtomicBool::new(false)),
                )
            }));
            done_tx.send(r.is_err()).ok();
        })
        .expect("spawn loop-runner thread");
    // Before the fix the scope waited for the recorder thread forever.
    let panicked = done_rx
        .recv_timeout(std::time::Duration::from_secs(20))
        .expect("rt-loop ended after the panic");
    assert!(panicked, "the panic reached the caller");
    runner.join().unwrap();
    let files = shm_types::episode::list_episodes(&dir).unwrap();
    assert_eq!(files.len(), 1, "{files:?}");
    // Finished and readable (no chunk ever came, so it holds the episode's frame only).
    shm_types::episode::Episode::read(&files[0]).unwrap();
}
