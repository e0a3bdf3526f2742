//! A UDP nudge sender: device state in, numbered packets out.

use std::net::{SocketAddr, UdpSocket};

use nalgebra::{UnitQuaternion, Vector3};
use rt_loop::nudge_auth::NudgeKey;
use rt_loop::nudge_packet::{NudgePacket, PACKET_LEN};
use shm_types::clock::monotonic_now_ns;

/// What a nudge device reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeviceState {
    /// The correction button is held.
    pub button: bool,
    /// Device position, m.
    pub position: Vector3<f64>,
    /// Device orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Gripper override (0 closed … 1 open), when one is given.
    pub gripper: Option<f64>,
}

impl Default for DeviceState {
    fn default() -> Self {
        Self {
            button: false,
            position: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
            gripper: None,
        }
    }
}

impl DeviceState {
    /// The packet for this state.
    pub fn packet(&self, sequence: u32, stamp_ns: u64) -> NudgePacket {
        let q = self.rotation.quaternion();
        NudgePacket {
            button: self.button,
            gripper_valid: self.gripper.is_some(),
            sequence,
            stamp_ns,
            position: [self.position.x, self.position.y, self.position.z],
            orientation: [q.w, q.i, q.j, q.k],
            gripper: self.gripper.unwrap_or(0.0).clamp(0.0, 1.0),
        }
    }
}

/// Sends device states to one address, numbering the packets.
pub struct NudgeSender {
    socket: UdpSocket,
    to: SocketAddr,
    sequence: u32,
    key: Option<NudgeKey>,
}

impl NudgeSender {
    /// A sender to `to` from an ephemeral local port.
    pub fn new(to: SocketAddr) -> std::io::Result<Self> {
        let local: SocketAddr = if to.is_ipv4() {
            "0.0.0.0:0".parse().expect("valid")
        } else {
            "[::]:0".parse().expect("valid")
        };
        Ok(Self {
            socket: UdpSocket::bind(local)?,
            to,
            sequence: 0,
            key: None,
        })
    }

    /// A sender to `to` that signs with the key in `key_file` when one is given (the same file
    /// as rt-loop's `[nudge_input] key_file`); a missing or unreadable key is an error.
    pub fn open(to: SocketAddr, key_file: Option<&std::path::Path>) -> anyhow::Result<Self> {
        let key = key_file.map(NudgeKey::from_file).transpose()?;
        Ok(Self::new(to)?.with_key(key))
    }

    /// Signs every packet with `key` (rt-loop's `[nudge_input] key_file`).
    pub fn with_key(mut self, key: Option<NudgeKey>) -> Self {
        self.key = key;
        self
    }

    /// The local address packets leave from (what rt-loop's `[nudge_input] device` names).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Sends one packet stamped now; returns its sequence number.
    pub fn send(&mut self, state: &DeviceState) -> std::io::Result<u32> {
        self.sequence = self.sequence.wrapping_add(1);
        let mut bytes = [0u8; PACKET_LEN];
        state
            .packet(self.sequence, monotonic_now_ns())
            .encode(&mut bytes);
        match &self.key {
            Some(key) => self.socket.send_to(&key.sign(&bytes), self.to)?,
            None => self.socket.send_to(&bytes, self.to)?,
        };
        Ok(self.sequence)
    }
}
