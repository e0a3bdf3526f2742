//! The nudge senders: scripts parse and interpolate as documented, and their packets arrive
//! at rt-loop's nudge input intact and in order.

use nalgebra::{UnitQuaternion, Vector3};
use nudge::keyboard::{KeyEffect, KeyStep, apply_key};
use nudge::script::{parse_segment, play, state_at};
use nudge::{DeviceState, NudgeSender};
use rt_loop::nudge_auth::{KEY_LEN, NudgeKey};
use rt_loop::nudge_input::NudgeInput;
use rt_loop::nudge_packet::NudgeIntake;

#[test]
fn segments_parse_and_refuse_bad_fields() {
    let s = parse_segment("2,button,dy=0.03,rz=0.1,grip=0").unwrap();
    assert_eq!(s.duration_s, 2.0);
    assert!(s.button);
    assert_eq!(s.displacement, Vector3::new(0.0, 0.03, 0.0));
    assert_eq!(s.rotation, Vector3::new(0.0, 0.0, 0.1));
    assert_eq!(s.gripper, Some(0.0));
    assert!(parse_segment("x").is_err());
    assert!(parse_segment("-1").is_err());
    assert!(parse_segment("1,dq=3").is_err());
    assert!(parse_segment("1,grip=2").is_err());
    assert!(parse_segment("1,dx=nan").is_err());
}

#[test]
fn script_ramps_between_segment_targets() {
    let segs = [
        parse_segment("1").unwrap(),
        parse_segment("2,button,dx=0.04,rz=0.2").unwrap(),
    ];
    let origin = DeviceState::default();
    let a = state_at(&segs, &origin, 0.5).unwrap();
    assert!(!a.button && a.position == Vector3::zeros());
    let b = state_at(&segs, &origin, 2.0).unwrap();
    assert!(b.button);
    assert!((b.position - Vector3::new(0.02, 0.0, 0.0)).norm() < 1e-12);
    let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1);
    assert!(b.rotation.angle_to(&expected) < 1e-12);
    assert!(state_at(&segs, &origin, 3.0).is_none());
}

#[test]
fn played_packets_reach_the_loop_input_in_order() {
    let mut input = NudgeInput::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let mut sender = NudgeSender::new(input.local_addr().unwrap()).unwrap();
    let segs = [parse_segment("0.2,button,dz=0.01").unwrap()];
    let sent = play(&mut sender, &segs, &DeviceState::default(), 100.0).unwrap();
    let mut intake = NudgeIntake::new();
    // Loopback delivers at once; wait on the count, not on a fixed sleep.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while intake.accepted < sent && std::time::Instant::now() < deadline {
        input.poll(&mut intake, 1);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(intake.accepted, sent);
    assert_eq!(intake.dropped(), 0);
    let last = intake.latest().unwrap();
    assert!(!last.button, "the script ends with a release");
}

#[test]
fn with_a_device_address_another_sender_is_dropped_and_counted() {
    let input = NudgeInput::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let to = input.local_addr().unwrap();
    let mut device = NudgeSender::new(to).unwrap();
    let device_addr: std::net::SocketAddr =
        format!("127.0.0.1:{}", device.local_addr().unwrap().port())
            .parse()
            .unwrap();
    let mut input = input.only_from(Some(device_addr));
    let mut spoofer = NudgeSender::new(to).unwrap();
    let pressed = DeviceState {
        button: true,
        ..DeviceState::default()
    };
    // The spoofer's valid packets, with sequence numbers far ahead, then the device's.
    for _ in 0..3 {
        spoofer.send(&pressed).unwrap();
    }
    device.send(&DeviceState::default()).unwrap();
    let mut intake = NudgeIntake::new();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while (intake.accepted < 1 || input.foreign < 3) && std::time::Instant::now() < deadline {
        input.poll(&mut intake, 1);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(input.foreign, 3, "the spoofed packets are counted");
    assert_eq!(intake.accepted, 1, "only the device's packet is taken");
    assert!(
        !intake.latest().unwrap().button,
        "the spoofer pressed nothing"
    );
}

#[test]
fn with_a_key_an_unsigned_or_wrongly_signed_sender_is_dropped_and_counted() {
    let key = NudgeKey::new(&[0x42; KEY_LEN]);
    let input = NudgeInput::bind("127.0.0.1:0".parse().unwrap())
        .unwrap()
        .with_key(Some(key.clone()));
    let to = input.local_addr().unwrap();
    let mut input = input;
    let mut device = NudgeSender::new(to).unwrap().with_key(Some(key));
    let mut unsigned = NudgeSender::new(to).unwrap();
    let mut wrong = NudgeSender::new(to)
        .unwrap()
        .with_key(Some(NudgeKey::new(&[0x43; KEY_LEN])));
    let pressed = DeviceState {
        button: true,
        ..DeviceState::default()
    };
    for _ in 0..2 {
        unsigned.send(&pressed).unwrap();
        wrong.send(&pressed).unwrap();
    }
    device.send(&DeviceState::default()).unwrap();
    // The loop builds its intake from the input's key, as here.
    let mut intake = NudgeIntake::with_key(input.key().unwrap().clone());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while (intake.accepted < 1 || intake.bad_mac < 4) && std::time::Instant::now() < deadline {
        input.poll(&mut intake, 1);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(intake.bad_mac, 4, "the spoofed packets are counted");
    assert_eq!(intake.accepted, 1, "only the device's packet is taken");
    assert!(
        !intake.latest().unwrap().button,
        "the spoofers pressed nothing"
    );
}

#[test]
fn keyboard_keys_move_the_device() {
    let mut s = DeviceState::default();
    let step = KeyStep::default();
    assert_eq!(apply_key(&mut s, b'w', &step), KeyEffect::Changed);
    assert_eq!(apply_key(&mut s, b'a', &step), KeyEffect::Changed);
    assert!((s.position - Vector3::new(0.005, 0.005, 0.0)).norm() < 1e-12);
    apply_key(&mut s, b'u', &step);
    assert!((s.rotation.angle() - step.rotation).abs() < 1e-12);
    apply_key(&mut s, b' ', &step);
    assert!(s.button);
    apply_key(&mut s, b'g', &step);
    assert_eq!(s.gripper, Some(0.0));
    apply_key(&mut s, b'g', &step);
    assert_eq!(s.gripper, Some(1.0));
    apply_key(&mut s, b'c', &step);
    assert_eq!(s.gripper, None);
    assert_eq!(apply_key(&mut s, b'?', &step), KeyEffect::Ignored);
    assert_eq!(apply_key(&mut s, b'q', &step), KeyEffect::Quit);
}
