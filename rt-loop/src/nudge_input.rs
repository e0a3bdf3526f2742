//! The UDP edge of the nudge input: a non-blocking socket (loopback by default) drained every
//! cycle into a [`NudgeIntake`]. With a device address set ([`NudgeInput::only_from`]),
//! datagrams from any other sender are dropped and counted before they are decoded.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use crate::nudge_auth::{AUTH_PACKET_LEN, NudgeKey};
use crate::nudge_packet::NudgeIntake;

/// Default address the loop listens on for nudge packets.
pub const DEFAULT_NUDGE_ADDR: &str = "127.0.0.1:30110";

/// Most datagrams taken per cycle (a flood cannot stall the loop).
pub const MAX_DATAGRAMS_PER_CYCLE: usize = 64;

/// A bound, non-blocking nudge socket.
pub struct NudgeInput {
    socket: UdpSocket,
    buffer: [u8; 2 * AUTH_PACKET_LEN],
    device: Option<SocketAddr>,
    key: Option<NudgeKey>,
    /// Receive errors other than "would block".
    pub errors: u64,
    /// Datagrams dropped because another address than the device sent them.
    pub foreign: u64,
}

impl NudgeInput {
    /// Binds to `addr` (use a loopback address unless the device is on another machine).
    pub fn bind(addr: SocketAddr) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            buffer: [0; 2 * AUTH_PACKET_LEN],
            device: None,
            key: None,
            errors: 0,
            foreign: 0,
        })
    }

    /// Takes datagrams only from `device`: its IP address, and its port unless that is 0.
    /// Another local user's process on a shared loopback cannot bind the device's port while
    /// the device holds it, so a fixed device port shuts such senders out too.
    pub fn only_from(mut self, device: Option<SocketAddr>) -> Self {
        self.device = device;
        self
    }

    /// Requires datagrams signed with `key` ([`crate::nudge_auth`]); the loop's intake takes
    /// the key from here.
    pub fn with_key(mut self, key: Option<NudgeKey>) -> Self {
        self.key = key;
        self
    }

    /// The shared key datagrams must be signed with, when one is configured.
    pub fn key(&self) -> Option<&NudgeKey> {
        self.key.as_ref()
    }

    fn accepts(&self, from: SocketAddr) -> bool {
        self.device
            .is_none_or(|d| d.ip() == from.ip() && (d.port() == 0 || d.port() == from.port()))
    }

    /// The bound address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Takes every waiting datagram (up to [`MAX_DATAGRAMS_PER_CYCLE`]) into `intake`;
    /// returns how many were read.
    pub fn poll(&mut self, intake: &mut NudgeIntake, now_ns: u64) -> usize {
        let mut n = 0;
        while n < MAX_DATAGRAMS_PER_CYCLE {
            match self.socket.recv_from(&mut self.buffer) {
                Ok((_, from)) if !self.accepts(from) => {
                    self.foreign += 1;
                    n += 1;
                }
                Ok((len, _)) => {
                    // A datagram longer than the buffer arrives truncated and fails the length
                    // check, as it should.
                    intake.offer(&self.buffer[..len], now_ns);
                    n += 1;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => {
                    self.errors += 1;
                    break;
                }
            }
        }
        n
    }
}
