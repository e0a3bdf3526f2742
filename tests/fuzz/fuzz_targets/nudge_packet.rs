//! Datagrams on the nudge port: a packet decodes to finite, bounded values with a unit
//! quaternion, or is refused; the intake counts every datagram once and never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rt_loop::nudge_packet::{MAX_DEVICE_POSITION_M, NudgeIntake, NudgePacket, PACKET_LEN};

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = NudgePacket::decode(data) {
        assert_eq!(data.len(), PACKET_LEN);
        assert!(
            p.position
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_DEVICE_POSITION_M)
        );
        let n: f64 = p.orientation.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-9, "orientation norm² {n}");
        assert!((0.0..=1.0).contains(&p.gripper));
    }
    // The same bytes as a run of datagrams into the intake.
    let mut intake = NudgeIntake::new();
    let mut offered = 0u64;
    for (i, chunk) in data.chunks(PACKET_LEN).enumerate() {
        intake.offer(chunk, i as u64 * 1_000_000);
        offered += 1;
    }
    assert_eq!(intake.accepted + intake.dropped(), offered);
});
