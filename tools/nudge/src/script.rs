//! Scripted nudges: a list of segments, each ramping the device pose linearly to its target
//! over its duration, sent at a fixed rate. The text form of one segment is
//! `DURATION_S[,button][,dx=M][,dy=M][,dz=M][,rx=RAD][,ry=RAD][,rz=RAD][,grip=0..1]`: the
//! displacement and world-axis EulerXYZ rotation (from the start pose) reached at the end of
//! the segment, whether the button is held during it, and an optional gripper override.

use std::time::Duration;

use nalgebra::Vector3;
use shm_types::clock::monotonic_now_ns;
use shm_types::interpolation::slerp;
use shm_types::pose::from_euler_xyz;

use super::sender::{DeviceState, NudgeSender};

/// One segment of a script.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Length, s.
    pub duration_s: f64,
    /// Button held during the segment.
    pub button: bool,
    /// Device displacement from the start, reached at the segment's end, m.
    pub displacement: Vector3<f64>,
    /// Device rotation from the start (EulerXYZ about world axes), reached at the end, rad.
    pub rotation: Vector3<f64>,
    /// Gripper override during the segment.
    pub gripper: Option<f64>,
}

/// Parses one segment from its text form.
pub fn parse_segment(text: &str) -> Result<Segment, String> {
    let mut parts = text.split(',');
    let duration_s: f64 =
        parts.next().unwrap_or("").trim().parse().map_err(|_| {
            format!("segment {text:?}: the first field must be a duration in seconds")
        })?;
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(format!("segment {text:?}: duration must be > 0"));
    }
    let mut s = Segment {
        duration_s,
        button: false,
        displacement: Vector3::zeros(),
        rotation: Vector3::zeros(),
        gripper: None,
    };
    for part in parts {
        let part = part.trim();
        if part == "button" {
            s.button = true;
            continue;
        }
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| format!("segment {text:?}: bad field {part:?}"))?;
        let v: f64 = value
            .parse()
            .map_err(|_| format!("segment {text:?}: {key} needs a number"))?;
        if !v.is_finite() {
            return Err(format!("segment {text:?}: {key} must be finite"));
        }
        match key {
            "dx" => s.displacement.x = v,
            "dy" => s.displacement.y = v,
            "dz" => s.displacement.z = v,
            "rx" => s.rotation.x = v,
            "ry" => s.rotation.y = v,
            "rz" => s.rotation.z = v,
            "grip" if (0.0..=1.0).contains(&v) => s.gripper = Some(v),
            "grip" => return Err(format!("segment {text:?}: grip must be in [0, 1]")),
            _ => return Err(format!("segment {text:?}: unknown field {key:?}")),
        }
    }
    Ok(s)
}

/// The device state `t_s` seconds into a script that starts at `origin` (None past its end).
pub fn state_at(segments: &[Segment], origin: &DeviceState, t_s: f64) -> Option<DeviceState> {
    let mut start_disp = Vector3::zeros();
    let mut start_rot = Vector3::zeros();
    let mut t0 = 0.0;
    for s in segments {
        if t_s < t0 + s.duration_s {
            let f = ((t_s - t0) / s.duration_s).clamp(0.0, 1.0);
            let disp = start_disp + (s.displacement - start_disp) * f;
            let r = slerp(&from_euler_xyz(&start_rot), &from_euler_xyz(&s.rotation), f);
            return Some(DeviceState {
                button: s.button,
                position: origin.position + disp,
                rotation: r * origin.rotation,
                gripper: s.gripper,
            });
        }
        start_disp = s.displacement;
        start_rot = s.rotation;
        t0 += s.duration_s;
    }
    None
}

/// Total length of a script, s.
pub fn duration_s(segments: &[Segment]) -> f64 {
    segments.iter().map(|s| s.duration_s).sum()
}

/// Plays a script at `rate_hz` through `sender`, then sends a final released packet;
/// returns the number of packets sent.
pub fn play(
    sender: &mut NudgeSender,
    segments: &[Segment],
    origin: &DeviceState,
    rate_hz: f64,
) -> std::io::Result<u64> {
    let period_ns = (1e9 / rate_hz.max(1.0)) as u64;
    let start = monotonic_now_ns();
    let mut sent = 0;
    let mut next = start;
    loop {
        let t = (monotonic_now_ns() - start) as f64 * 1e-9;
        let Some(state) = state_at(segments, origin, t) else {
            break;
        };
        sender.send(&state)?;
        sent += 1;
        next += period_ns;
        let now = monotonic_now_ns();
        if next > now {
            std::thread::sleep(Duration::from_nanos(next - now));
        }
    }
    sender.send(&DeviceState {
        button: false,
        ..*origin
    })?;
    Ok(sent + 1)
}
