//! Shared test scaffolding: a scripted chunk source that answers requests after a latency,
//! following a known path, and a robot that tracks its command perfectly.
#![allow(dead_code)]

use nalgebra::{UnitQuaternion, Vector3};
use rt_loop::control_core::{Command, ROBOT_MODE_RUNNING, RobotFeedback, SAFETY_MODE_NORMAL};
use shm_types::dims::{ACTION_PERIOD_NS, H_PRED};
use shm_types::header::Header;
use shm_types::inference_to_rt::{ActionChunk, WireAction};
use shm_types::rt_to_inference::ChunkRequest;
use shm_types::{Action, Pose};

/// Start of simulated time, ns.
pub const T0: u64 = 1_000_000_000;

/// The path starts moving this long after `T0` (a policy's first chunk starts where the robot
/// is), ns.
pub const STILL_NS: u64 = 500_000_000;

/// A smooth path: still until `T0 + STILL_NS`, then a horizontal circle of radius 5 cm at
/// 0.3 rad/s (1.5 cm/s), slowly turning.
pub fn path(t_ns: u64) -> Action {
    let t = (t_ns.saturating_sub(T0 + STILL_NS)) as f64 * 1e-9;
    let w = 0.3;
    let position = Vector3::new(
        0.45 + 0.05 * (w * t).sin(),
        -0.15 + 0.05 * (w * t).cos(),
        0.35,
    );
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * t)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Action::new(Pose::new(position, rotation), 1.0)
}

/// The chunk answering `req`, following `path` plus a constant `bias` (m), with row `first`
/// due at the requested start (as a policy's chunk: its earlier rows lie in the past, and
/// here they are 1 m off the path, so executing one would show).
pub fn chunk_for(req: &ChunkRequest, bias: Vector3<f64>, first: usize) -> ActionChunk {
    let mut c = ActionChunk {
        header: Header::new(req.request_seq, req.header.stamp_ns),
        request_seq: req.request_seq,
        start_stamp_ns: req.start_stamp_ns,
        observation_stamp_ns: req.observation_stamp_ns,
        policy_id: 42,
        first_index: first as u32,
        ..ActionChunk::default()
    };
    for k in 0..H_PRED {
        let due = (req.start_stamp_ns + k as u64 * ACTION_PERIOD_NS)
            .saturating_sub(first as u64 * ACTION_PERIOD_NS);
        let mut a = path(due);
        a.pose.position += bias;
        if k < first {
            a.pose.position.z += 1.0;
        }
        c.actions[k] = WireAction::from_action(&a);
        c.x0[k] = [k as f32 * 0.01; 10];
    }
    c
}

/// A scripted inference process: answers each request `latency_ns` later.
pub struct ScriptedInference {
    pub latency_ns: u64,
    pub pending: Option<(u64, ChunkRequest)>,
    pub alive: bool,
    pub bias_per_chunk: Vector3<f64>,
    pub answered: u64,
    /// Row of each chunk due at the requested start.
    pub first_index: usize,
}

impl ScriptedInference {
    pub fn new(latency_ns: u64) -> Self {
        Self {
            latency_ns,
            pending: None,
            alive: true,
            bias_per_chunk: Vector3::zeros(),
            answered: 0,
            first_index: 0,
        }
    }

    pub fn request(&mut self, req: &ChunkRequest, now_ns: u64) {
        self.pending = Some((now_ns + self.latency_ns, *req));
    }

    pub fn poll(&mut self, now_ns: u64) -> Option<ActionChunk> {
        match self.pending {
            Some((due, req)) if self.alive && now_ns >= due => {
                self.pending = None;
                self.answered += 1;
                // Alternate the bias so consecutive chunks disagree where they overlap.
                let sign = if self.answered.is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                };
                Some(chunk_for(
                    &req,
                    self.bias_per_chunk * sign,
                    self.first_index,
                ))
            }
            _ => None,
        }
    }
}

/// A robot that is exactly where it was last commanded.
pub struct PerfectRobot {
    pub feedback: RobotFeedback,
}

impl PerfectRobot {
    pub fn at(action: &Action, now_ns: u64) -> Self {
        Self {
            feedback: RobotFeedback {
                received_ns: now_ns,
                tcp_pose: action.pose,
                gripper: action.gripper,
                robot_mode: ROBOT_MODE_RUNNING,
                safety_mode: SAFETY_MODE_NORMAL,
            },
        }
    }

    pub fn apply(&mut self, command: &Command, now_ns: u64) {
        if let Command::Servo { pose, gripper } = command {
            self.feedback.tcp_pose = *pose;
            self.feedback.gripper = *gripper;
        }
        self.feedback.received_ns = now_ns;
    }
}
