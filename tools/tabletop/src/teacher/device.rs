//! The device sample a VR controller streams, and its nudge packet encoding.

use nalgebra::{UnitQuaternion, Vector3};

/// Size of a nudge packet, bytes.
pub const NUDGE_PACKET_LEN: usize = 84;

/// A device sample: what a VR controller streams.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeviceSample {
    /// The correction button is held.
    pub button: bool,
    /// Sender's sequence number.
    pub sequence: u32,
    /// Sender's stamp, ns.
    pub stamp_ns: u64,
    /// Device position, m (the device frame is calibrated to the robot base frame).
    pub position: Vector3<f64>,
    /// Device orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Gripper override, if any.
    pub gripper: Option<f64>,
}

impl DeviceSample {
    /// The nudge packet (little-endian: magic `FCNG`, u16 version 1, u16 flags (bit 0 button,
    /// bit 1 gripper valid), u32 sequence, u64 stamp, f64×3 position, f64×4 quaternion w x y z,
    /// f64 gripper).
    pub fn to_packet(&self) -> [u8; NUDGE_PACKET_LEN] {
        let mut out = [0u8; NUDGE_PACKET_LEN];
        let flags = u16::from(self.button) | (u16::from(self.gripper.is_some()) << 1);
        out[0..4].copy_from_slice(b"FCNG");
        out[4..6].copy_from_slice(&1u16.to_le_bytes());
        out[6..8].copy_from_slice(&flags.to_le_bytes());
        out[8..12].copy_from_slice(&self.sequence.to_le_bytes());
        out[12..20].copy_from_slice(&self.stamp_ns.to_le_bytes());
        let q = self.rotation.quaternion();
        let floats = [
            self.position.x,
            self.position.y,
            self.position.z,
            q.w,
            q.i,
            q.j,
            q.k,
            self.gripper.unwrap_or(1.0),
        ];
        for (i, v) in floats.iter().enumerate() {
            out[20 + 8 * i..28 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        out
    }
}
