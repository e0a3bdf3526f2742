//! This project's RTDE client and servo program against the simulator over loopback sockets:
//! trajectory following with bounded lag, protective stops the client reports, the watchdog,
//! and malformed input closing the connection without harming the server.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use rtde::{
    RegisterRange, RobotStateSample, RtdeClient, RtdeConfig, ScriptParams, ScriptState,
    ServoCommand,
};
use ur_sim::{ServerConfig, UrSimServer, kinematics};

fn start() -> UrSimServer {
    UrSimServer::start(ServerConfig::ephemeral()).expect("simulator starts")
}

fn client(server: &UrSimServer, registers: RegisterRange) -> RtdeClient {
    client_with_watchdog(server, registers, ScriptParams::default().watchdog_cycles)
}

/// A client whose servo program stops after `watchdog_cycles` cycles without a command.
fn client_with_watchdog(
    server: &UrSimServer,
    registers: RegisterRange,
    watchdog_cycles: u32,
) -> RtdeClient {
    let a = server.addrs();
    let cfg = RtdeConfig {
        host: a.rtde.ip().to_string(),
        rtde_port: a.rtde.port(),
        script_port: a.primary.port(),
        read_timeout: Duration::from_millis(500),
        script: ScriptParams {
            registers,
            watchdog_cycles,
            ..Default::default()
        },
        ..Default::default()
    };
    RtdeClient::connect(&cfg).expect("set-up and handshake")
}

fn dist(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Runs `cycles` cycles; `target(k, state)` gives the command (None: send nothing).
fn run(
    c: &mut RtdeClient,
    s: &mut RobotStateSample,
    cycles: usize,
    mut f: impl FnMut(usize, &RobotStateSample) -> Option<ServoCommand>,
) {
    for k in 0..cycles {
        c.receive(s).expect("state package");
        if let Some(mut cmd) = f(k, s) {
            cmd.watchdog = c.next_watchdog();
            c.send(&cmd).expect("send");
        }
    }
}

#[test]
fn tcp_follows_a_trajectory_with_bounded_lag() {
    let server = start();
    // A stalled test thread must not trip the watchdog (tested on its own below).
    let mut c = client_with_watchdog(&server, RegisterRange::Upper, 60);
    assert_eq!(c.controller_version().major, 3);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    assert!(s.program_running());
    assert_eq!(s.script_state, ScriptState::Ready);
    let p0 = s.actual_tcp_pose;
    // 10 cm along x and 5 cm down in 1.5 s (minimum jerk), then hold 0.5 s.
    let target_at = |t: f64| {
        let u = (t / 1.5).clamp(0.0, 1.0);
        let sm = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
        let mut p = p0;
        p[0] += 0.10 * sm;
        p[2] -= 0.05 * sm;
        p
    };
    let t0 = s.timestamp;
    let mut max_lag: f64 = 0.0;
    let mut servoing = 0;
    // Lag is the controller's following error; after a stall of this test thread (a state
    // read over 12 ms after the one before) the arm waited on a late command, so the next
    // 25 cycles (200 ms) are left out of it.
    let (mut last_read, mut settle) = (Instant::now(), 0usize);
    run(&mut c, &mut s, 250, |_, s| {
        let t = s.timestamp - t0;
        let now = Instant::now();
        if now.duration_since(last_read) > Duration::from_millis(12) {
            settle = 25;
        }
        last_read = now;
        if settle == 0 {
            max_lag = max_lag.max(dist(&s.actual_tcp_pose, &target_at(t)));
        }
        settle = settle.saturating_sub(1);
        servoing += (s.script_state == ScriptState::Servoing) as usize;
        Some(ServoCommand {
            target_tcp_pose: target_at(t + 0.008),
            gripper: 0.2,
            active: true,
            watchdog: 0,
        })
    });
    assert!(
        !s.protective_stopped(),
        "no protective stop on a smooth trajectory"
    );
    assert!(
        servoing > 240,
        "program reported servoing in {servoing} of 250 cycles"
    );
    assert!(max_lag < 0.015, "lag {max_lag} m over 0.015 m");
    let end = target_at(10.0);
    assert!(
        dist(&s.actual_tcp_pose, &end) < 1e-3,
        "final error {}",
        dist(&s.actual_tcp_pose, &end)
    );
    // The pose the controller reports is the forward kinematics of its joints.
    let (dp, dr) = kinematics::pose_error(&kinematics::forward(&s.actual_q), &s.actual_tcp_pose);
    assert!(dp < 1e-9 && dr < 1e-9);
    // The gripper moved towards the command with finite speed.
    assert!(
        (s.gripper_opening - 0.2).abs() < 1e-9,
        "gripper {}",
        s.gripper_opening
    );
    c.stop_program().unwrap();
    run(&mut c, &mut s, 10, |_, _| None);
    assert!(!s.program_running());
}

#[test]
fn unreachable_target_gives_a_protective_stop_the_client_reports() {
    let server = start();
    let mut c = client(&server, RegisterRange::Lower);
    let mut s = RobotStateSample::default();
    let mut stopped_at = None;
    run(&mut c, &mut s, 30, |k, s| {
        if stopped_at.is_none() && s.protective_stopped() {
            stopped_at = Some(k);
        }
        let mut far = s.actual_tcp_pose;
        far[0] = 3.0;
        Some(ServoCommand {
            target_tcp_pose: far,
            gripper: -1.0,
            active: true,
            watchdog: 0,
        })
    });
    assert!(
        stopped_at.is_some_and(|k| k < 5),
        "protective stop at {stopped_at:?}"
    );
    assert_eq!(s.script_state, ScriptState::Unreachable);
    assert!(!s.program_running());
    assert_eq!(s.safety_mode, 3);
}

#[test]
fn speed_limit_violation_gives_a_protective_stop() {
    let server = start();
    let mut c = client(&server, RegisterRange::Upper);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    let mut jump = s.actual_tcp_pose;
    jump[1] += 0.25; // 25 cm in one 8 ms cycle
    run(&mut c, &mut s, 20, |_, _| {
        Some(ServoCommand {
            target_tcp_pose: jump,
            gripper: -1.0,
            active: true,
            watchdog: 0,
        })
    });
    assert!(s.protective_stopped());
    assert!(!s.program_running());
    let fault = server.with_sim(|sim| sim.arm.fault());
    assert!(
        matches!(fault, Some(ur_sim::Fault::JointSpeedLimit { .. })),
        "{fault:?}"
    );
    // The arm never jumped: it is within a few mm of where it was.
    let p = server.with_sim(|sim| sim.arm.tcp_pose());
    assert!(dist(&p, &s.actual_tcp_pose) < 0.01);
}

#[test]
fn watchdog_stops_the_robot_when_the_loop_stops_writing() {
    let server = start();
    let mut c = client(&server, RegisterRange::Upper);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    let p0 = s.actual_tcp_pose;
    run(&mut c, &mut s, 60, |k, _| {
        let mut p = p0;
        p[0] += 0.0005 * k as f64; // 6 cm/s
        Some(ServoCommand {
            target_tcp_pose: p,
            gripper: -1.0,
            active: true,
            watchdog: 0,
        })
    });
    assert!(
        s.actual_qd.iter().any(|v| v.abs() > 1e-3),
        "moving before the loop stops"
    );
    let t_stop = s.timestamp;
    // The loop keeps reading but stops writing.
    let mut ended_at = None;
    run(&mut c, &mut s, 60, |_, s| {
        if ended_at.is_none() && !s.program_running() {
            ended_at = Some(s.timestamp - t_stop);
        }
        None
    });
    assert_eq!(s.script_state, ScriptState::WatchdogStop);
    let after = ended_at.expect("program ended");
    // 12 cycles after the last command the controller saw (about 14 from the last state read
    // here): not much sooner, and that command may have reached it a few cycles late.
    assert!(after >= 0.008 * 10.0, "watchdog after only {after} s");
    assert!(after <= 0.008 * 24.0, "watchdog after {after} s");
    assert!(
        s.actual_qd.iter().all(|v| v.abs() < 1e-9),
        "robot stopped: {:?}",
        s.actual_qd
    );
}

fn closed_within(stream: &mut TcpStream, d: Duration) -> bool {
    stream
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    while start.elapsed() < d {
        match stream.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return true,
        }
    }
    false
}

#[test]
fn malformed_input_closes_the_connection_and_the_server_lives_on() {
    let server = start();
    let addr = server.addrs().rtde;
    let cases: [&[u8]; 5] = [
        &[0, 3, b'X'],                                                  // unknown type
        &[0, 1, b'V'],                                                  // size below the header
        &[0, 6, b'V', 0, 2, 9], // size field lying (V carries 2 bytes)
        &[0, 5, b'U', 7, 1],    // data for a recipe never set up
        &[0, 11, b'I', b'n', b'o', b'p', b'e', b'_', b'x', b'y', b'z'], // ok: NOT_FOUND reply, stays open
    ];
    for (i, bytes) in cases.iter().enumerate() {
        let mut st = TcpStream::connect(addr).unwrap();
        st.write_all(bytes).unwrap();
        // Malformed input is closed at once (5 s leaves room for a stalled server thread);
        // the well-formed case stays open (half a second is enough to see that).
        let wait = if i < 4 {
            Duration::from_secs(5)
        } else {
            Duration::from_millis(500)
        };
        let closed = closed_within(&mut st, wait);
        assert_eq!(closed, i < 4, "case {i}");
    }
    // Truncated header, then the client hangs up: no harm done.
    let mut st = TcpStream::connect(addr).unwrap();
    st.write_all(&[0]).unwrap();
    drop(st);
    // An unusable input recipe answers NOT_FOUND (recipe id 0).
    let mut st = TcpStream::connect(addr).unwrap();
    st.write_all(&[0, 11, b'I', b'n', b'o', b'p', b'e', b'_', b'x', b'y', b'z'])
        .unwrap();
    st.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    let mut buf = [0u8; 64];
    let n = st.read(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"\x00\x0dI\x00NOT_FOUND");
    // The server still serves a full client.
    let mut c = client(&server, RegisterRange::Upper);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    assert!(s.program_running());
}

#[test]
fn a_poll_after_a_backlog_takes_the_newest_state_and_leaves_none_behind() {
    let server = start();
    let mut c = client(&server, RegisterRange::Lower);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).expect("first state package");
    // 0.4 s without reading: about 50 state packages wait, more than one read takes.
    std::thread::sleep(Duration::from_millis(400));
    let mut newest = s;
    assert!(c.try_receive(&mut newest).expect("poll"), "no state taken");
    assert!(
        newest.timestamp - s.timestamp > 0.35,
        "took a state {:.3} s after the first, not the newest",
        newest.timestamp - s.timestamp
    );
    // The next package is the one the controller sends after the newest: nothing older was
    // left in the socket.
    let mut next = newest;
    c.receive(&mut next).expect("next state package");
    let gap = next.timestamp - newest.timestamp;
    assert!(
        (0.004..0.012).contains(&gap),
        "the next state came {gap:.4} s after the polled one (one period is 0.008 s)"
    );
}
