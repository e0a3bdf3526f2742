//! Nudging from the keyboard, for a person without a VR headset: keys move and turn a virtual
//! device; the correction key engages the correction (as the VR controller's button does);
//! packets go out at a fixed rate through a [`NudgeSender`].
//!
//! Keys: `w`/`s` ±x, `a`/`d` ±y, `r`/`f` ±z (one step each); `i`/`k`, `j`/`l`, `u`/`o`
//! rotate about world x, y, z; space engages or releases the correction (a terminal reports no
//! key releases, so the hold key toggles: press to hold, press again to release); `g`
//! toggles the gripper override between closed and open, `c` clears it; `0` puts the device
//! back at its origin; `q` or Ctrl-C quits (releasing first).

use nalgebra::{UnitQuaternion, Vector3};

use super::sender::DeviceState;

/// Step sizes of the keyboard device.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyStep {
    /// Translation per key press, m.
    pub translation: f64,
    /// Rotation per key press, rad.
    pub rotation: f64,
}

impl Default for KeyStep {
    fn default() -> Self {
        Self {
            translation: 0.005,
            rotation: 2f64.to_radians(),
        }
    }
}

/// What a key did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyEffect {
    /// The device state changed.
    Changed,
    /// The key means nothing.
    Ignored,
    /// Quit.
    Quit,
}

/// Applies one key to the device state.
pub fn apply_key(state: &mut DeviceState, key: u8, step: &KeyStep) -> KeyEffect {
    let t = step.translation;
    let r = step.rotation;
    let mv = |s: &mut DeviceState, d: Vector3<f64>| s.position += d;
    let turn = |s: &mut DeviceState, axis: Vector3<f64>| {
        s.rotation = UnitQuaternion::from_scaled_axis(axis * r) * s.rotation;
    };
    match key {
        b'w' => mv(state, Vector3::new(t, 0.0, 0.0)),
        b's' => mv(state, Vector3::new(-t, 0.0, 0.0)),
        b'a' => mv(state, Vector3::new(0.0, t, 0.0)),
        b'd' => mv(state, Vector3::new(0.0, -t, 0.0)),
        b'r' => mv(state, Vector3::new(0.0, 0.0, t)),
        b'f' => mv(state, Vector3::new(0.0, 0.0, -t)),
        b'i' => turn(state, Vector3::x()),
        b'k' => turn(state, -Vector3::x()),
        b'j' => turn(state, Vector3::y()),
        b'l' => turn(state, -Vector3::y()),
        b'u' => turn(state, Vector3::z()),
        b'o' => turn(state, -Vector3::z()),
        b' ' => state.button = !state.button,
        b'g' => state.gripper = Some(if state.gripper == Some(0.0) { 1.0 } else { 0.0 }),
        b'c' => state.gripper = None,
        b'0' => {
            state.position = Vector3::zeros();
            state.rotation = UnitQuaternion::identity();
        }
        b'q' | 3 => return KeyEffect::Quit,
        _ => return KeyEffect::Ignored,
    }
    KeyEffect::Changed
}

/// The terminal in raw mode (no echo, no line buffering) until dropped.
pub struct RawTerminal {
    saved: libc::termios,
}

impl RawTerminal {
    /// Puts standard input into raw mode.
    pub fn enter() -> std::io::Result<Self> {
        // SAFETY: a zeroed termios is a valid output buffer for tcgetattr.
        let mut saved: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: fd 0 and a valid termios pointer.
        if unsafe { libc::tcgetattr(0, &mut saved) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut raw = saved;
        raw.c_lflag &= !(libc::ICANON | libc::ECHO | libc::ISIG);
        raw.c_cc[libc::VMIN] = 0;
        raw.c_cc[libc::VTIME] = 0;
        // SAFETY: fd 0 and a valid termios pointer.
        if unsafe { libc::tcsetattr(0, libc::TCSANOW, &raw) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Self { saved })
    }

    /// Waits up to `timeout_ms` for a key; returns it.
    pub fn key(&self, timeout_ms: i32) -> std::io::Result<Option<u8>> {
        let mut fds = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let n = unsafe { libc::poll(&mut fds, 1, timeout_ms) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == std::io::ErrorKind::Interrupted {
                Ok(None)
            } else {
                Err(e)
            };
        }
        if n == 0 {
            return Ok(None);
        }
        let mut b = 0u8;
        // SAFETY: reads at most one byte into `b`.
        let r = unsafe { libc::read(0, (&mut b as *mut u8).cast(), 1) };
        Ok((r == 1).then_some(b))
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        // SAFETY: restores the attributes read in `enter`.
        unsafe { libc::tcsetattr(0, libc::TCSANOW, &self.saved) };
    }
}
