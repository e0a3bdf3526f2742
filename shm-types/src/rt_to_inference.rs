//! Payloads from rt-loop to inference (and tools): `robot_state`, `chunk_request`.

use crate::header::{Header, zero_copy_payload};

/// Bit in [`RobotState::flags`]: the control script on the controller runs.
pub const FLAG_SCRIPT_RUNNING: u32 = 1 << 0;
/// Bit in [`RobotState::flags`]: rt-loop is commanding the robot this cycle.
pub const FLAG_COMMANDING: u32 = 1 << 1;
/// Bit in [`RobotState::flags`]: a correction offset is active (the nudge mask).
pub const FLAG_CORRECTING: u32 = 1 << 2;
/// Bit in [`RobotState::flags`]: the robot is in a protective stop or e-stop.
pub const FLAG_STOPPED: u32 = 1 << 3;

/// Robot state published by rt-loop every control cycle.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotState {
    /// Payload header.
    pub header: Header,
    /// Controller timestamp (s since controller start).
    pub controller_time_s: f64,
    /// Measured TCP pose: x, y, z (m), rotation vector (rad), base frame.
    pub tcp_pose: [f64; 6],
    /// TCP pose the controller is servoing to.
    pub target_tcp_pose: [f64; 6],
    /// Measured joint positions (rad).
    pub joint_positions: [f64; 6],
    /// Measured joint velocities (rad/s).
    pub joint_velocities: [f64; 6],
    /// Gripper opening, 0 (closed) … 1 (open).
    pub gripper: f64,
    /// RTDE robot_mode.
    pub robot_mode: i32,
    /// RTDE safety_mode.
    pub safety_mode: i32,
    /// RTDE runtime_state.
    pub runtime_state: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
}
zero_copy_payload!(RobotState, "flowcorrect::RobotState::v3");

/// Request for the next action chunk.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChunkRequest {
    /// Payload header.
    pub header: Header,
    /// Request number; the answering chunk carries it back.
    pub request_seq: u64,
    /// Monotonic time at which the chunk's first action must be executed, ns.
    pub start_stamp_ns: u64,
    /// Monotonic time of the newest observation the chunk must be conditioned on, ns.
    pub observation_stamp_ns: u64,
    /// Episode the request belongs to (0 when none is running).
    pub episode: u64,
}
zero_copy_payload!(ChunkRequest, "flowcorrect::ChunkRequest::v3");

const _: () = assert!(core::mem::size_of::<RobotState>() == 24 + 8 + 4 * 48 + 8 + 16);
const _: () = assert!(core::mem::align_of::<RobotState>() == 8);
const _: () = assert!(core::mem::size_of::<ChunkRequest>() == 24 + 32);
