//! The nudge UDP packet: a sans-IO codec and the intake that orders and counts packets.
//!
//! Layout (little-endian, [`PACKET_LEN`] = 84 bytes):
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 4]` | magic `b"FCNG"` |
//! | 4 | u16 | version = 1 |
//! | 6 | u16 | flags: bit 0 button held, bit 1 gripper override valid; other bits zero |
//! | 8 | u32 | sequence (per sender, wrapping) |
//! | 12 | u64 | sender monotonic stamp, ns |
//! | 20 | f64 × 3 | device position, m, each within ±[`MAX_DEVICE_POSITION_M`] |
//! | 44 | f64 × 4 | device orientation quaternion w, x, y, z (unit) |
//! | 76 | f64 | gripper command, 0 closed … 1 open |

use crate::nudge_auth::NudgeKey;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Size of one packet, bytes.
pub const PACKET_LEN: usize = 84;
/// First four bytes of every packet.
pub const MAGIC: [u8; 4] = *b"FCNG";
/// Packet version this build reads and writes.
pub const VERSION: u16 = 1;
/// Flag: the device's correction button is held.
pub const FLAG_BUTTON: u16 = 1 << 0;
/// Flag: the gripper field carries an override.
pub const FLAG_GRIPPER: u16 = 1 << 1;
/// Largest |coordinate| of a device position, m. A VR tracking volume spans a few metres; far
/// larger values are garbage or hostile, and two of them in a row (−1e308 then +1e308) would
/// give an infinite displacement.
pub const MAX_DEVICE_POSITION_M: f64 = 100.0;
/// Largest deviation of the quaternion's norm from 1 that is accepted (then normalised).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// One nudge-device sample as sent on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NudgePacket {
    /// The correction button is held.
    pub button: bool,
    /// `gripper` is an override to apply.
    pub gripper_valid: bool,
    /// Sender's sequence number.
    pub sequence: u32,
    /// Sender's monotonic stamp, ns.
    pub stamp_ns: u64,
    /// Device position, m.
    pub position: [f64; 3],
    /// Device orientation quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// Gripper command, 0 (closed) … 1 (open).
    pub gripper: f64,
}

/// Why a datagram is not a nudge packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The datagram is not [`PACKET_LEN`] bytes.
    #[error("nudge packet must be {PACKET_LEN} bytes, got {0}")]
    Length(usize),
    /// The magic is not `FCNG`.
    #[error("nudge packet has a wrong magic")]
    Magic,
    /// Another packet version.
    #[error("nudge packet version {0} is not supported (expected {VERSION})")]
    Version(u16),
    /// Reserved flag bits are set.
    #[error("nudge packet sets unknown flags {0:#06x}")]
    Flags(u16),
    /// A number is NaN or infinite.
    #[error("nudge packet carries a non-finite number")]
    NonFinite,
    /// A position coordinate is beyond ±[`MAX_DEVICE_POSITION_M`].
    #[error("nudge packet position is beyond ±{MAX_DEVICE_POSITION_M} m")]
    Position,
    /// The orientation is not a unit quaternion.
    #[error("nudge packet orientation is not a unit quaternion")]
    Quaternion,
    /// The gripper command is outside [0, 1].
    #[error("nudge packet gripper command is outside [0, 1]")]
    Gripper,
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(a)
}

impl NudgePacket {
    /// Writes the packet into `out`.
    pub fn encode(&self, out: &mut [u8; PACKET_LEN]) {
        let mut flags = 0u16;
        if self.button {
            flags |= FLAG_BUTTON;
        }
        if self.gripper_valid {
            flags |= FLAG_GRIPPER;
        }
        out[0..4].copy_from_slice(&MAGIC);
        out[4..6].copy_from_slice(&VERSION.to_le_bytes());
        out[6..8].copy_from_slice(&flags.to_le_bytes());
        out[8..12].copy_from_slice(&self.sequence.to_le_bytes());
        out[12..20].copy_from_slice(&self.stamp_ns.to_le_bytes());
        let gripper = [self.gripper];
        let floats = self
            .position
            .iter()
            .chain(self.orientation.iter())
            .chain(gripper.iter());
        for (i, v) in floats.enumerate() {
            out[20 + 8 * i..28 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Reads and validates a packet. The orientation comes back normalised.
    pub fn decode(bytes: &[u8]) -> Result<Self, PacketError> {
        if bytes.len() != PACKET_LEN {
            return Err(PacketError::Length(bytes.len()));
        }
        if bytes[0..4] != MAGIC {
            return Err(PacketError::Magic);
        }
        let version = u16::from_le_bytes([bytes[4], bytes[5]]);
        if version != VERSION {
            return Err(PacketError::Version(version));
        }
        let flags = u16::from_le_bytes([bytes[6], bytes[7]]);
        if flags & !(FLAG_BUTTON | FLAG_GRIPPER) != 0 {
            return Err(PacketError::Flags(flags));
        }
        let sequence = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        let mut stamp = [0u8; 8];
        stamp.copy_from_slice(&bytes[12..20]);
        let position = [f64_at(bytes, 20), f64_at(bytes, 28), f64_at(bytes, 36)];
        let q = [
            f64_at(bytes, 44),
            f64_at(bytes, 52),
            f64_at(bytes, 60),
            f64_at(bytes, 68),
        ];
        let gripper = f64_at(bytes, 76);
        if position.iter().chain(q.iter()).any(|v| !v.is_finite()) || !gripper.is_finite() {
            return Err(PacketError::NonFinite);
        }
        if position.iter().any(|v| v.abs() > MAX_DEVICE_POSITION_M) {
            return Err(PacketError::Position);
        }
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(PacketError::Quaternion);
        }
        if !(0.0..=1.0).contains(&gripper) {
            return Err(PacketError::Gripper);
        }
        Ok(Self {
            button: flags & FLAG_BUTTON != 0,
            gripper_valid: flags & FLAG_GRIPPER != 0,
            sequence,
            stamp_ns: u64::from_le_bytes(stamp),
            position,
            orientation: [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm],
            gripper,
        })
    }

    /// The device position as a vector.
    pub fn position_vector(&self) -> Vector3<f64> {
        Vector3::new(self.position[0], self.position[1], self.position[2])
    }

    /// The device orientation as a rotation.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.orientation;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }
}

/// A nudge sample as the filter sees it: the packet plus its local receive time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NudgeSample {
    /// Local monotonic time the packet arrived, ns.
    pub received_ns: u64,
    /// The button is held.
    pub button: bool,
    /// Device position, m.
    pub position: Vector3<f64>,
    /// Device orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Gripper override, when the packet carries one.
    pub gripper: Option<f64>,
}

/// Sans-IO intake of nudge datagrams: decodes, drops malformed and out-of-order packets (and
/// counts them), keeps the newest sample. With a shared key ([`NudgeIntake::with_key`]) it
/// takes only authenticated datagrams ([`crate::nudge_auth`]) whose sender stamp is later
/// than every one taken before.
#[derive(Clone, Debug, Default)]
pub struct NudgeIntake {
    key: Option<NudgeKey>,
    last_sequence: Option<u32>,
    last_stamp_ns: Option<u64>,
    last_accept_ns: u64,
    latest: Option<NudgeSample>,
    /// Datagrams that did not decode.
    pub malformed: u64,
    /// Packets older than (or equal to) one already accepted.
    pub out_of_order: u64,
    /// Packets accepted.
    pub accepted: u64,
    /// Datagrams refused by the key: unsigned, of another length, or a wrong tag.
    pub bad_mac: u64,
    /// Authenticated packets whose sender stamp is not later than one already taken (a replay).
    pub replayed: u64,
}

/// After this long without an accepted packet any sequence number is taken (the sender may
/// have restarted), ns.
pub const SEQUENCE_RESET_NS: u64 = 500_000_000;

impl NudgeIntake {
    /// An empty intake that takes unauthenticated packets.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty intake that takes only datagrams signed with `key`.
    pub fn with_key(key: NudgeKey) -> Self {
        Self {
            key: Some(key),
            ..Self::default()
        }
    }

    /// Whether the intake requires signed datagrams.
    pub fn keyed(&self) -> bool {
        self.key.is_some()
    }

    /// Offers one datagram received at `now_ns`; returns whether it was accepted.
    pub fn offer(&mut self, bytes: &[u8], now_ns: u64) -> bool {
        let bytes = match &self.key {
            None => bytes,
            Some(key) => match key.verify(bytes) {
                Some(packet) => packet,
                None => {
                    self.bad_mac += 1;
                    return false;
                }
            },
        };
        let packet = match NudgePacket::decode(bytes) {
            Ok(p) => p,
            Err(_) => {
                self.malformed += 1;
                return false;
            }
        };
        if self.key.is_some() && self.last_stamp_ns.is_some_and(|s| packet.stamp_ns <= s) {
            self.replayed += 1;
            return false;
        }
        if let Some(last) = self.last_sequence {
            let newer = (packet.sequence.wrapping_sub(last) as i32) > 0;
            let restarted = now_ns.saturating_sub(self.last_accept_ns) > SEQUENCE_RESET_NS;
            if !newer && !restarted {
                self.out_of_order += 1;
                return false;
            }
        }
        self.last_sequence = Some(packet.sequence);
        self.last_stamp_ns = Some(packet.stamp_ns);
        self.last_accept_ns = now_ns;
        self.accepted += 1;
        self.latest = Some(NudgeSample {
            received_ns: now_ns,
            button: packet.button,
            position: packet.position_vector(),
            rotation: packet.rotation(),
            gripper: packet.gripper_valid.then_some(packet.gripper),
        });
        true
    }

    /// The newest accepted sample.
    pub fn latest(&self) -> Option<&NudgeSample> {
        self.latest.as_ref()
    }

    /// All packets dropped (malformed, out of order, refused by the key, replayed).
    pub fn dropped(&self) -> u64 {
        self.malformed + self.out_of_order + self.bad_mac + self.replayed
    }
}
