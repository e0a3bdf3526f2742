//! The client against a misbehaving controller: every malformed or refused reply is an error
//! from `connect` (never a panic), and the connection is dropped.

use std::io::{Read, Write};
use std::net::TcpListener;
use std::time::Duration;

use rtde::messages::{ControllerVersion, encode};
use rtde::{FieldType, PackageType, RtdeClient, RtdeConfig, RtdeError};

/// A fake controller: answers `V` correctly, then replies to the next requests with `script`.
fn fake(replies: Vec<Vec<u8>>) -> RtdeConfig {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    std::thread::Builder::new()
        .name("fake-controller".into())
        .spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            let mut buf = [0u8; 4096];
            for r in replies {
                if s.read(&mut buf).unwrap_or(0) == 0 {
                    return;
                }
                if s.write_all(&r).is_err() {
                    return;
                }
            }
            // Then hold the connection until the client drops it.
            while s.read(&mut buf).unwrap_or(0) > 0 {}
        })
        .expect("spawn fake-controller thread");
    RtdeConfig {
        rtde_port: port,
        // Far beyond any scheduling delay of the fake's thread: a reply the fake sends is
        // always read, so each test sees the error of its reply, never a timeout instead.
        read_timeout: Duration::from_secs(5),
        upload_script: false,
        ..Default::default()
    }
}

fn pkg(f: impl FnOnce(&mut [u8]) -> Result<usize, RtdeError>) -> Vec<u8> {
    let mut b = [0u8; 1024];
    let n = f(&mut b).unwrap();
    b[..n].to_vec()
}

fn version_ok() -> Vec<u8> {
    pkg(|b| encode::accepted(b, PackageType::RequestProtocolVersion, true))
}

fn controller() -> Vec<u8> {
    pkg(|b| {
        encode::controller_version(
            b,
            &ControllerVersion {
                major: 3,
                minor: 15,
                bugfix: 7,
                build: 1,
            },
        )
    })
}

#[test]
fn unknown_package_type_is_an_error() {
    let cfg = fake(vec![vec![0, 3, b'X']]);
    assert!(matches!(
        RtdeClient::connect(&cfg),
        Err(RtdeError::UnknownPackageType(b'X'))
    ));
}

#[test]
fn lying_size_field_is_an_error() {
    // `V` reply claiming 6 bytes where the type carries 4.
    let cfg = fake(vec![vec![0, 6, b'V', 1, 0, 0]]);
    assert!(matches!(
        RtdeClient::connect(&cfg),
        Err(RtdeError::TrailingBytes(2))
    ));
}

#[test]
fn refused_protocol_version_is_an_error() {
    let cfg = fake(vec![pkg(|b| {
        encode::accepted(b, PackageType::RequestProtocolVersion, false)
    })]);
    assert!(matches!(
        RtdeClient::connect(&cfg),
        Err(RtdeError::Refused(_))
    ));
}

#[test]
fn not_found_output_is_an_error() {
    let mut types = rtde::client::OUTPUT_TYPES.to_vec();
    types[3] = FieldType::NotFound;
    let reply = pkg(|b| encode::setup_reply(b, PackageType::SetupOutputs, 1, &types));
    let cfg = fake(vec![version_ok(), controller(), reply]);
    assert!(matches!(
        RtdeClient::connect(&cfg),
        Err(RtdeError::FieldUnavailable {
            index: 3,
            ty: FieldType::NotFound
        })
    ));
}

#[test]
fn in_use_input_is_an_error() {
    let out =
        pkg(|b| encode::setup_reply(b, PackageType::SetupOutputs, 1, &rtde::client::OUTPUT_TYPES));
    let mut types = rtde::client::INPUT_TYPES.to_vec();
    types[0] = FieldType::InUse;
    let inp = pkg(|b| encode::setup_reply(b, PackageType::SetupInputs, 1, &types));
    let cfg = fake(vec![version_ok(), controller(), out, inp]);
    assert!(matches!(
        RtdeClient::connect(&cfg),
        Err(RtdeError::FieldUnavailable {
            index: 0,
            ty: FieldType::InUse
        })
    ));
}

#[test]
fn stream_cut_mid_reply_is_an_error() {
    // Half a controller-version reply, then the controller hangs up.
    let mut cfg = fake(vec![version_ok(), controller()[..8].to_vec()]);
    cfg.read_timeout = Duration::from_millis(300);
    let l = RtdeClient::connect(&cfg);
    assert!(
        matches!(l, Err(RtdeError::Timeout) | Err(RtdeError::Closed)),
        "{l:?}"
    );
}

#[test]
fn silent_controller_times_out() {
    let mut cfg = fake(vec![]);
    cfg.read_timeout = Duration::from_millis(300);
    assert!(matches!(RtdeClient::connect(&cfg), Err(RtdeError::Timeout)));
}

#[test]
fn a_controller_that_talks_but_never_replies_times_out() {
    // Answers the protocol version, then sends text messages every 10 ms and never the
    // controller version: every read gets data, so only the request's deadline ends it.
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    std::thread::Builder::new()
        .name("talking-fake".into())
        .spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            let mut buf = [0u8; 4096];
            if s.read(&mut buf).unwrap_or(0) == 0 || s.write_all(&version_ok()).is_err() {
                return;
            }
            let text = pkg(|b| encode::text(b, "still here", "fake", 1));
            let end = std::time::Instant::now() + Duration::from_secs(10);
            while std::time::Instant::now() < end && s.write_all(&text).is_ok() {
                std::thread::sleep(Duration::from_millis(10));
            }
        })
        .expect("spawn talking-fake thread");
    let cfg = RtdeConfig {
        rtde_port: port,
        read_timeout: Duration::from_millis(100),
        upload_script: false,
        ..Default::default()
    };
    let started = std::time::Instant::now();
    let r = RtdeClient::connect(&cfg);
    assert!(matches!(r, Err(RtdeError::Timeout)), "{r:?}");
    assert!(
        started.elapsed() < Duration::from_secs(8),
        "gave up after {:?}",
        started.elapsed()
    );
}
