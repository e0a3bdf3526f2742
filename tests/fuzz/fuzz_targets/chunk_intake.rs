//! Action chunks from inference (or whatever publishes on `action_chunk`) into rt-loop's core:
//! answers to its own requests whose contents are arbitrary (NaN, huge values, any start time
//! and first row). Whatever comes, every command is finite and no cycle moves the TCP further
//! than the envelope's speed allows: the robot never jumps.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::{UnitQuaternion, Vector3};
use rt_loop::control_core::{
    Command, ControlCore, CoreConfig, CycleInput, ROBOT_MODE_RUNNING, RobotFeedback,
    SAFETY_MODE_NORMAL,
};
use shm_types::Pose;
use shm_types::dims::{CONTROL_PERIOD_NS, H_PRED};
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::ChunkRequest;

const T0: u64 = 1_000_000_000;
/// Bytes one chunk takes: a start offset, a first row, then 7 f64 per row.
const CHUNK_BYTES: usize = 8 + 1 + H_PRED * 7 * 8;

fn f64_at(b: &[u8], i: usize) -> f64 {
    f64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"))
}

/// The chunk answering `req` with contents from `b`.
fn chunk(req: &ChunkRequest, b: &[u8]) -> ActionChunk {
    let mut c = ActionChunk {
        header: Header::new(req.request_seq, req.header.stamp_ns),
        request_seq: req.request_seq,
        start_stamp_ns: req
            .start_stamp_ns
            .wrapping_add(u64::from_le_bytes(b[0..8].try_into().expect("8 bytes")) % 2_000_000_000),
        observation_stamp_ns: req.observation_stamp_ns,
        first_index: u32::from(b[8]) % (H_PRED as u32 + 2),
        ..ActionChunk::default()
    };
    for (k, a) in c.actions.iter_mut().enumerate() {
        let at = 9 + k * 56;
        a.position = [f64_at(b, at), f64_at(b, at + 8), f64_at(b, at + 16)];
        a.rotation_vector = [f64_at(b, at + 24), f64_at(b, at + 32), f64_at(b, at + 40)];
        a.gripper = f64_at(b, at + 48);
    }
    c
}

fuzz_target!(|data: &[u8]| {
    let config = CoreConfig::default();
    let max_step = config.envelope.max_speed * CONTROL_PERIOD_NS as f64 * 1e-9;
    let start = Pose::new(
        Vector3::new(0.0, -0.62, 0.32),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let mut robot = RobotFeedback {
        received_ns: T0,
        tcp_pose: start,
        gripper: 1.0,
        robot_mode: ROBOT_MODE_RUNNING,
        safety_mode: SAFETY_MODE_NORMAL,
    };
    let mut core = ControlCore::new(config, &robot, T0, 1);
    let mut now = T0;
    let mut last = start.position;
    let mut pending: Option<ChunkRequest> = None;
    let mut chunks = data.chunks_exact(CHUNK_BYTES);
    for _ in 0..400 {
        now += CONTROL_PERIOD_NS;
        robot.received_ns = now;
        let answer = match (pending.take(), chunks.next()) {
            (Some(req), Some(b)) => Some(chunk(&req, b)),
            _ => None,
        };
        let out = core.step(&CycleInput {
            now_ns: now,
            robot: &robot,
            nudge: None,
            chunk: answer.as_ref(),
        });
        if let Some(r) = out.request {
            pending = Some(r);
        }
        if let Command::Servo { pose, gripper } = out.command {
            assert!(
                pose.is_finite() && gripper.is_finite(),
                "{pose:?} {gripper}"
            );
            let step = (pose.position - last).norm();
            assert!(
                step <= max_step * 1.0001 + 1e-9,
                "a {step} m step in one cycle"
            );
            last = pose.position;
            // A robot that follows its command exactly.
            robot.tcp_pose = pose;
            robot.gripper = gripper;
        }
    }
});
