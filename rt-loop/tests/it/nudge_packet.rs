//! The nudge packet codec and intake: layout, validation, ordering.

use rt_loop::nudge_auth::{AUTH_PACKET_LEN, KEY_LEN, NudgeKey};
use rt_loop::nudge_packet::{NudgeIntake, NudgePacket, PACKET_LEN, PacketError, SEQUENCE_RESET_NS};

fn packet(sequence: u32) -> NudgePacket {
    NudgePacket {
        button: true,
        gripper_valid: true,
        sequence,
        stamp_ns: 123_456_789,
        position: [0.1, -0.2, 0.3],
        orientation: [0.5f64.sqrt(), 0.0, 0.5f64.sqrt(), 0.0],
        gripper: 0.25,
    }
}

fn bytes(p: &NudgePacket) -> [u8; PACKET_LEN] {
    let mut b = [0u8; PACKET_LEN];
    p.encode(&mut b);
    b
}

#[test]
fn layout_is_the_documented_one() {
    let b = bytes(&packet(7));
    assert_eq!(&b[0..4], b"FCNG");
    assert_eq!(u16::from_le_bytes([b[4], b[5]]), 1);
    assert_eq!(u16::from_le_bytes([b[6], b[7]]), 0b11);
    assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()), 7);
    assert_eq!(
        u64::from_le_bytes(b[12..20].try_into().unwrap()),
        123_456_789
    );
    assert_eq!(f64::from_le_bytes(b[20..28].try_into().unwrap()), 0.1);
    assert_eq!(f64::from_le_bytes(b[36..44].try_into().unwrap()), 0.3);
    assert_eq!(
        f64::from_le_bytes(b[44..52].try_into().unwrap()),
        0.5f64.sqrt()
    );
    assert_eq!(f64::from_le_bytes(b[76..84].try_into().unwrap()), 0.25);
    assert_eq!(NudgePacket::decode(&b), Ok(packet(7)));
}

#[test]
fn malformed_packets_are_refused_with_a_reason() {
    let good = bytes(&packet(1));
    assert_eq!(
        NudgePacket::decode(&good[..83]),
        Err(PacketError::Length(83))
    );
    let mut b = good;
    b[0] = b'X';
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::Magic));
    let mut b = good;
    b[4] = 2;
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::Version(2)));
    let mut b = good;
    b[6] = 0b100;
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::Flags(0b100)));
    let mut b = good;
    b[20..28].copy_from_slice(&f64::NAN.to_le_bytes());
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::NonFinite));
    for huge in [-1e308, 1e308, 100.5] {
        let mut b = good;
        b[28..36].copy_from_slice(&f64::to_le_bytes(huge));
        assert_eq!(
            NudgePacket::decode(&b),
            Err(PacketError::Position),
            "{huge}"
        );
    }
    let mut b = good;
    b[44..52].copy_from_slice(&2.0f64.to_le_bytes());
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::Quaternion));
    let mut b = good;
    b[76..84].copy_from_slice(&1.5f64.to_le_bytes());
    assert_eq!(NudgePacket::decode(&b), Err(PacketError::Gripper));
}

#[test]
fn intake_drops_and_counts_out_of_order_and_malformed() {
    let mut intake = NudgeIntake::new();
    assert!(intake.offer(&bytes(&packet(10)), 1_000));
    assert!(!intake.offer(&bytes(&packet(9)), 2_000));
    assert!(!intake.offer(&bytes(&packet(10)), 3_000));
    assert!(!intake.offer(b"garbage", 4_000));
    assert!(intake.offer(&bytes(&packet(11)), 5_000));
    assert_eq!(
        (intake.accepted, intake.out_of_order, intake.malformed),
        (2, 2, 1)
    );
    assert_eq!(intake.dropped(), 3);
    let latest = intake.latest().unwrap();
    assert_eq!(latest.received_ns, 5_000);
    assert_eq!(latest.gripper, Some(0.25));
    // Sequence numbers wrap.
    let mut intake = NudgeIntake::new();
    assert!(intake.offer(&bytes(&packet(u32::MAX)), 0));
    assert!(intake.offer(&bytes(&packet(0)), 1));
    // A sender that restarts (sequence back to 0) is taken after a silence.
    assert!(intake.offer(&bytes(&packet(500)), 2));
    assert!(!intake.offer(&bytes(&packet(1)), 3));
    assert!(intake.offer(&bytes(&packet(1)), 3 + SEQUENCE_RESET_NS + 1));
}

/// A packet stamped `stamp_ns` with sequence `sequence`, signed with `key`.
fn signed(key: &NudgeKey, sequence: u32, stamp_ns: u64) -> [u8; AUTH_PACKET_LEN] {
    key.sign(&bytes(&NudgePacket {
        stamp_ns,
        ..packet(sequence)
    }))
}

#[test]
fn a_keyed_intake_takes_only_signed_fresh_packets_and_counts_the_rest() {
    let key = NudgeKey::new(&[0x5a; KEY_LEN]);
    let mut intake = NudgeIntake::with_key(key.clone());
    assert!(intake.keyed());
    let t = 1_000_000_000u64;
    let first = signed(&key, 1, 10);
    assert!(intake.offer(&first, t));
    let taken = *intake.latest().unwrap();
    // An unsigned packet, one signed with another key, one with a flipped bit: refused.
    assert!(!intake.offer(&bytes(&packet(2)), t + 1));
    assert!(!intake.offer(&signed(&NudgeKey::new(&[0x5b; KEY_LEN]), 3, 20), t + 2));
    let mut tampered = signed(&key, 4, 30);
    tampered[20] ^= 0x01;
    assert!(!intake.offer(&tampered, t + 3));
    assert_eq!(intake.bad_mac, 3);
    // The recorded first packet sent again after a silence that lets the sequence restart:
    // its stamp is not later than the last one taken, so it is a replay.
    let later = t + SEQUENCE_RESET_NS + 1;
    assert!(!intake.offer(&first, later));
    assert_eq!(intake.replayed, 1);
    assert_eq!(
        intake.latest(),
        Some(&taken),
        "nothing refused changed the sample"
    );
    assert_eq!(intake.accepted, 1);
    assert_eq!(intake.dropped(), 4);
    // The device restarting its sequence numbers with a later stamp is taken.
    assert!(intake.offer(&signed(&key, 1, 40), later + 1));
    assert_eq!(intake.accepted, 2);
}

#[test]
fn an_open_intake_refuses_signed_datagrams_as_malformed() {
    let key = NudgeKey::new(&[1; KEY_LEN]);
    let mut intake = NudgeIntake::new();
    assert!(!intake.offer(&signed(&key, 1, 10), 0));
    assert_eq!((intake.malformed, intake.bad_mac), (1, 0));
}
