//! `RtdeClient::try_receive` against the simulator: it takes the newest of the packages that
//! queued up, reports a silent controller as a timeout once `read_timeout` has passed, and a
//! closed connection as `Closed`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rtde::{RobotStateSample, RtdeClient, RtdeConfig, RtdeError};
use ur_sim::{ServerConfig, UrSimServer};

fn connect(server: &UrSimServer) -> RtdeClient {
    connect_with_timeout(server, Duration::from_millis(150))
}

fn connect_with_timeout(server: &UrSimServer, read_timeout: Duration) -> RtdeClient {
    let a = server.addrs();
    RtdeClient::connect(&RtdeConfig {
        host: a.rtde.ip().to_string(),
        rtde_port: a.rtde.port(),
        script_port: a.primary.port(),
        read_timeout,
        upload_script: false,
        ..Default::default()
    })
    .expect("RTDE set-up")
}

/// Polls until `try_receive` gives something other than `Ok(false)` or `limit` passes.
fn poll_until(
    c: &mut RtdeClient,
    s: &mut RobotStateSample,
    limit: Duration,
) -> Option<Result<bool, RtdeError>> {
    let start = Instant::now();
    while start.elapsed() < limit {
        match c.try_receive(s) {
            Ok(false) => std::thread::sleep(Duration::from_millis(1)),
            other => return Some(other),
        }
    }
    None
}

#[test]
fn newest_package_wins_after_a_pause() {
    let _serial = integration_tests::one_at_a_time();
    let server = Arc::new(UrSimServer::start(ServerConfig::ephemeral()).unwrap());
    // Long enough that the freeze below is never a timeout.
    let mut c = connect_with_timeout(&server, Duration::from_secs(10));
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    let first = s.timestamp;
    // About 12 packages queue up (125 Hz).
    std::thread::sleep(Duration::from_millis(100));
    // Freeze the controller: its tick writes every package under the lock, so while the
    // lock is held the socket holds all of them, the newest stamped with the sim's time now.
    let (locked_tx, locked_rx) = std::sync::mpsc::channel();
    let (release_tx, release_rx) = std::sync::mpsc::channel::<()>();
    let frozen = {
        let server = server.clone();
        std::thread::Builder::new()
            .name("frozen-sim".into())
            .spawn(move || {
                server.with_sim(|sim| {
                    locked_tx.send(sim.timestamp()).unwrap();
                    release_rx.recv().ok();
                })
            })
            .expect("spawn frozen-sim thread")
    };
    let frozen_at = locked_rx.recv().unwrap();
    assert!(frozen_at > first, "packages queued during the pause");
    assert!(c.try_receive(&mut s).unwrap(), "queued packages are taken");
    assert_eq!(
        s.timestamp, frozen_at,
        "the newest package is the one taken"
    );
    // Nothing left over, and a `false` leaves the sample as it was.
    let before = s;
    assert!(
        !c.try_receive(&mut s).unwrap(),
        "older packages left behind"
    );
    assert_eq!(s, before);
    release_tx.send(()).unwrap();
    frozen.join().unwrap();
    let mut next = RobotStateSample::default();
    c.receive(&mut next).unwrap();
    assert!(next.timestamp > frozen_at, "packages flow again");
}

#[test]
fn a_silent_controller_is_a_timeout() {
    let _serial = integration_tests::one_at_a_time();
    let server = Arc::new(UrSimServer::start(ServerConfig::ephemeral()).unwrap());
    let mut c = connect(&server);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    // Freeze the controller (its tick and sessions wait on the lock) until the timeout is
    // seen, 10 s at most.
    let (locked_tx, locked_rx) = std::sync::mpsc::channel();
    let (release_tx, release_rx) = std::sync::mpsc::channel::<()>();
    let frozen = {
        let server = server.clone();
        std::thread::Builder::new()
            .name("frozen-sim".into())
            .spawn(move || {
                server.with_sim(|_| {
                    locked_tx.send(()).unwrap();
                    release_rx.recv_timeout(Duration::from_secs(10)).ok();
                })
            })
            .expect("spawn frozen-sim thread")
    };
    locked_rx.recv().unwrap();
    // Packages sent before the freeze may still be read; then silence past the timeout.
    let mut saw = None;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(5) {
        match c.try_receive(&mut s) {
            Ok(_) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => {
                saw = Some((e, start.elapsed()));
                break;
            }
        }
    }
    release_tx.send(()).ok();
    frozen.join().unwrap();
    let (e, after) = saw.expect("an error while the controller is silent");
    assert!(
        matches!(e, RtdeError::Timeout),
        "expected a timeout, got {e:?} after {after:?}"
    );
}

#[test]
fn a_closed_connection_is_closed() {
    let _serial = integration_tests::one_at_a_time();
    let server = UrSimServer::start(ServerConfig::ephemeral()).unwrap();
    let mut c = connect(&server);
    let mut s = RobotStateSample::default();
    c.receive(&mut s).unwrap();
    drop(server);
    let got = poll_until(&mut c, &mut s, Duration::from_secs(2));
    assert!(
        matches!(got, Some(Err(RtdeError::Closed | RtdeError::Io(_)))),
        "expected the connection closed, got {got:?}"
    );
}
