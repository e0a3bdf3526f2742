//! Payloads from inference to rt-loop: `action_chunk`.

use crate::action::Action;
use crate::dims::{ACTION_DIM, H_PRED};
use crate::header::{Header, zero_copy_payload};
use crate::pose::Pose;

/// One action on the wire: TCP pose (position, rotation vector) and gripper opening.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WireAction {
    /// Position, m, base frame.
    pub position: [f64; 3],
    /// Rotation vector (axis · angle), rad, base frame.
    pub rotation_vector: [f64; 3],
    /// Gripper opening, 0 (closed) … 1 (open).
    pub gripper: f64,
}

impl WireAction {
    /// Wire form of an action.
    pub fn from_action(a: &Action) -> Self {
        let r = a.pose.rotation_vector();
        Self {
            position: [a.pose.position.x, a.pose.position.y, a.pose.position.z],
            rotation_vector: [r.x, r.y, r.z],
            gripper: a.gripper,
        }
    }

    /// The action this wire form carries.
    pub fn to_action(&self) -> Action {
        let p = self.position;
        let r = self.rotation_vector;
        Action {
            pose: Pose::from_rtde(&[p[0], p[1], p[2], r[0], r[1], r[2]]),
            gripper: self.gripper,
        }
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(self.rotation_vector.iter())
            .all(|v| v.is_finite())
            && self.gripper.is_finite()
    }
}

/// An action chunk: the policy's H actions at 10 Hz. Row `first_index` is due at
/// `start_stamp_ns`, row k at `start_stamp_ns + (k − first_index) · 0.1 s`: the policy predicts
/// from the oldest observation frame on, so the rows before `first_index` lie in the past when
/// the chunk arrives and are never executed (ManiFlow executes from the newest frame's row
/// plus the inference latency).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionChunk {
    /// Payload header.
    pub header: Header,
    /// The request this chunk answers.
    pub request_seq: u64,
    /// Monotonic time row `first_index` is due, ns (copied from the request).
    pub start_stamp_ns: u64,
    /// Monotonic time of the newest observation used, ns.
    pub observation_stamp_ns: u64,
    /// Id of the policy package (first 8 bytes of its sha256, big-endian).
    pub policy_id: u64,
    /// Id of the adapter package, 0 when none is loaded.
    pub adapter_id: u64,
    /// Version of the adapter package, 0 when none is loaded.
    pub adapter_version: u32,
    /// 1 when the gate chose the adapted head for this chunk.
    pub gate_open: u32,
    /// Gate output α in [0, 1] (0 without an adapter).
    pub gate_alpha: f32,
    /// Inference latency of this chunk, µs.
    pub latency_us: u32,
    /// The row executed first (at most `H_PRED − H_EXEC`).
    pub first_index: u32,
    /// Zero (keeps the actions 8-byte aligned).
    pub reserved: u32,
    /// The actions, 0.1 s apart.
    pub actions: [WireAction; H_PRED],
    /// The ODE's starting noise x0, in normalised policy space.
    pub x0: [[f32; ACTION_DIM]; H_PRED],
    /// The seam guide the chunk was sampled under, normalised policy space: rows of the chunk
    /// before it at the same times (rows whose weight is 0 are unused).
    pub guide: [[f32; ACTION_DIM]; H_PRED],
    /// How strongly each row was pinned to its guide row, in [0, 1] (all 0: sampled freely).
    pub guide_weights: [f32; H_PRED],
}
zero_copy_payload!(ActionChunk, "flowcorrect::ActionChunk::v3");

impl Default for ActionChunk {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_seq: 0,
            start_stamp_ns: 0,
            observation_stamp_ns: 0,
            policy_id: 0,
            adapter_id: 0,
            adapter_version: 0,
            gate_open: 0,
            gate_alpha: 0.0,
            latency_us: 0,
            first_index: 0,
            reserved: 0,
            actions: [WireAction::default(); H_PRED],
            x0: [[0.0; ACTION_DIM]; H_PRED],
            guide: [[0.0; ACTION_DIM]; H_PRED],
            guide_weights: [0.0; H_PRED],
        }
    }
}

impl ActionChunk {
    /// Whether every action and every x0 entry is finite.
    pub fn is_finite(&self) -> bool {
        self.actions.iter().all(WireAction::is_finite)
            && self.x0.iter().flatten().all(|v| v.is_finite())
            && self.gate_alpha.is_finite()
    }
}

const _: () = assert!(core::mem::size_of::<WireAction>() == 56);
const _: () = assert!(
    core::mem::size_of::<ActionChunk>()
        == 24 + 40 + 24 + 56 * H_PRED + 2 * 4 * ACTION_DIM * H_PRED + 4 * H_PRED
);
const _: () = assert!(core::mem::align_of::<ActionChunk>() == 8);
