//! Layout checks of the shared-memory payloads beyond the compile-time asserts: every payload is
//! `repr(C)` with the header first, and its zero-copy type name carries the layout version.

use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use shm_types::camera_to_inference::PointCloud;
use shm_types::header::{Header, LAYOUT_VERSION};
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::rt_to_tools::Telemetry;
use shm_types::trainer_to_inference::{AdapterAction, AdapterCommand};

#[test]
fn header_is_first_in_every_payload() {
    assert_eq!(core::mem::offset_of!(RobotState, header), 0);
    assert_eq!(core::mem::offset_of!(ChunkRequest, header), 0);
    assert_eq!(core::mem::offset_of!(ActionChunk, header), 0);
    assert_eq!(core::mem::offset_of!(PointCloud, header), 0);
    assert_eq!(core::mem::offset_of!(AdapterCommand, header), 0);
    assert_eq!(core::mem::offset_of!(Telemetry, header), 0);
    assert!(Header::new(1, 2).is_current());
    assert_eq!(Header::new(1, 2).layout_version, LAYOUT_VERSION);
}

#[test]
fn type_names_are_versioned_and_distinct() {
    // SAFETY: reading the type names has no preconditions beyond the impls' own guarantees.
    let names = unsafe {
        [
            <RobotState as ZeroCopySend>::type_name(),
            <ChunkRequest as ZeroCopySend>::type_name(),
            <ActionChunk as ZeroCopySend>::type_name(),
            <PointCloud as ZeroCopySend>::type_name(),
            <AdapterCommand as ZeroCopySend>::type_name(),
            <Telemetry as ZeroCopySend>::type_name(),
        ]
    };
    for (i, a) in names.iter().enumerate() {
        assert!(a.ends_with(&format!("::v{LAYOUT_VERSION}")), "{a}");
        for b in &names[i + 1..] {
            assert_ne!(a, b);
        }
    }
}

#[test]
fn adapter_command_path_round_trip_and_bounds() {
    let c = AdapterCommand::load("/tmp/adapter-7", 7, [3; 32]).unwrap();
    assert_eq!(c.path_str(), Some("/tmp/adapter-7"));
    assert_eq!(AdapterAction::from_u32(c.action), Some(AdapterAction::Load));
    assert!(AdapterCommand::load(&"x".repeat(513), 1, [0; 32]).is_none());
    let mut bad = c;
    bad.path_len = 10_000;
    assert_eq!(bad.path_str(), None);
    assert_eq!(AdapterAction::from_u32(99), None);
}

#[test]
fn point_cloud_count_cannot_overrun() {
    let pc = PointCloud {
        count: u32::MAX,
        ..Default::default()
    };
    assert_eq!(pc.valid().len(), shm_types::dims::POINT_CAPACITY);
}
