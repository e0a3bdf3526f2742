//! The safety envelope: every commanded pose stays inside a workspace box, under a maximum TCP
//! speed and acceleration (linear and angular), and every offset under a maximum size. A command
//! that would leave the envelope is clamped and counted, never sent raw.

use nalgebra::Vector3;
use shm_types::pose::{rotation_from_vector, rotation_to_vector};
use shm_types::{Offset, Pose};

/// Envelope limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvelopeConfig {
    /// Lower corner of the workspace box (base frame), m.
    pub workspace_min: [f64; 3],
    /// Upper corner of the workspace box (base frame), m.
    pub workspace_max: [f64; 3],
    /// Maximum TCP speed, m/s.
    pub max_speed: f64,
    /// Maximum TCP acceleration, m/s².
    pub max_acceleration: f64,
    /// Maximum TCP angular speed, rad/s.
    pub max_angular_speed: f64,
    /// Maximum TCP angular acceleration, rad/s².
    pub max_angular_acceleration: f64,
    /// Maximum translation of a correction offset, m.
    pub max_offset_translation: f64,
    /// Maximum rotation angle of a correction offset, rad.
    pub max_offset_rotation: f64,
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            workspace_min: [-1.2, -1.2, 0.0],
            workspace_max: [1.2, 1.2, 1.2],
            max_speed: 0.25,
            max_acceleration: 1.5,
            max_angular_speed: 1.0,
            max_angular_acceleration: 6.0,
            max_offset_translation: 0.15,
            max_offset_rotation: 0.6,
        }
    }
}

impl EnvelopeConfig {
    /// Checks that every limit is finite and positive and the box is not empty.
    pub fn validate(&self) -> Result<(), String> {
        let items = [
            ("max_speed", self.max_speed),
            ("max_acceleration", self.max_acceleration),
            ("max_angular_speed", self.max_angular_speed),
            ("max_angular_acceleration", self.max_angular_acceleration),
            ("max_offset_translation", self.max_offset_translation),
            ("max_offset_rotation", self.max_offset_rotation),
        ];
        for (name, v) in items {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("envelope.{name} must be finite and > 0, got {v}"));
            }
        }
        for i in 0..3 {
            let (lo, hi) = (self.workspace_min[i], self.workspace_max[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!(
                    "envelope workspace axis {i}: need min < max, got {lo} .. {hi}"
                ));
            }
        }
        Ok(())
    }

    /// Whether a position lies inside the workspace box.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.workspace_min[i] && p[i] <= self.workspace_max[i])
    }
}

/// The envelope state: the last command and its velocities.
#[derive(Clone, Debug)]
pub struct Envelope {
    config: EnvelopeConfig,
    last: Pose,
    velocity: Vector3<f64>,
    angular_velocity: Vector3<f64>,
    last_desired: Pose,
    /// Commands clamped (any limit) since start.
    pub clamps: u64,
}

/// Limits `desired` (a change per second) against the previous `velocity`: speed ≤ `vmax`,
/// change ≤ `amax · dt`. Returns the velocity and whether anything was cut.
fn limit_velocity(
    desired: Vector3<f64>,
    velocity: &Vector3<f64>,
    vmax: f64,
    amax: f64,
    dt: f64,
) -> (Vector3<f64>, bool) {
    let mut v = desired;
    let mut cut = false;
    let n = v.norm();
    if n > vmax {
        v *= vmax / n;
        cut = true;
    }
    let dv = v - velocity;
    let dn = dv.norm();
    let dmax = amax * dt;
    if dn > dmax {
        v = velocity + dv * (dmax / dn);
        cut = true;
    }
    (v, cut)
}

/// `v` scaled down to norm `limit` when longer.
pub(crate) fn cap_norm(v: Vector3<f64>, limit: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > limit { v * (limit / n) } else { v }
}

impl Envelope {
    /// An envelope whose last command is `start` (the measured pose), at rest.
    pub fn new(config: EnvelopeConfig, start: Pose) -> Self {
        Self {
            config,
            last: start,
            velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            last_desired: start,
            clamps: 0,
        }
    }

    /// The limits.
    pub fn config(&self) -> &EnvelopeConfig {
        &self.config
    }

    /// The last pose commanded.
    pub fn last(&self) -> &Pose {
        &self.last
    }

    /// Linear velocity of the last command, m/s.
    pub fn velocity(&self) -> &Vector3<f64> {
        &self.velocity
    }

    /// Clamps an offset to the maximum size; returns whether it was cut (and counts it). An
    /// offset that is not finite is no correction at all: it becomes the identity.
    pub fn clamp_offset(&mut self, offset: &mut Offset) -> bool {
        let finite = offset.translation.iter().all(|v| v.is_finite())
            && offset.rotation.coords.iter().all(|v| v.is_finite())
            && offset.gripper.is_none_or(|g| g.is_finite());
        if !finite {
            *offset = Offset::identity();
            self.clamps += 1;
            return true;
        }
        let mut cut = false;
        let n = offset.translation.norm();
        if n > self.config.max_offset_translation {
            offset.translation *= self.config.max_offset_translation / n;
            cut = true;
        }
        let rv = rotation_to_vector(&offset.rotation);
        let a = rv.norm();
        if a > self.config.max_offset_rotation {
            offset.rotation = rotation_from_vector(&(rv * (self.config.max_offset_rotation / a)));
            cut = true;
        }
        if cut {
            self.clamps += 1;
        }
        cut
    }

    /// The command for a cycle of `dt_s` towards `desired`: inside the box, speed- and
    /// acceleration-limited. A non-finite `desired` holds the last command (decelerating).
    pub fn limit(&mut self, desired: &Pose, dt_s: f64) -> Pose {
        let c = &self.config;
        let mut cut = false;
        let mut target = if desired.is_finite() {
            *desired
        } else {
            cut = true;
            self.last
        };
        for i in 0..3 {
            let v = target.position[i].clamp(c.workspace_min[i], c.workspace_max[i]);
            if v != target.position[i] {
                target.position[i] = v;
                cut = true;
            }
        }
        // Speed towards the target is also capped by what can still be braked within the
        // remaining distance (plus the target's own speed), so a target that stops is
        // approached without overshoot.
        let err = target.position - self.last.position;
        let target_speed = (target.position - self.last_desired.position).norm() / dt_s;
        let want_v = cap_norm(
            err / dt_s,
            target_speed + (2.0 * c.max_acceleration * err.norm()).sqrt(),
        );
        let (v, cut_v) = limit_velocity(
            want_v,
            &self.velocity,
            c.max_speed,
            c.max_acceleration,
            dt_s,
        );
        let err_r = rotation_to_vector(&(target.rotation * self.last.rotation.inverse()));
        let target_w =
            rotation_to_vector(&(target.rotation * self.last_desired.rotation.inverse()));
        let cap_w =
            target_w.norm() / dt_s + (2.0 * c.max_angular_acceleration * err_r.norm()).sqrt();
        let want_w = cap_norm(err_r / dt_s, cap_w);
        self.last_desired = target;
        let (w, cut_w) = limit_velocity(
            want_w,
            &self.angular_velocity,
            c.max_angular_speed,
            c.max_angular_acceleration,
            dt_s,
        );
        let mut position = self.last.position + v * dt_s;
        for i in 0..3 {
            position[i] = position[i].clamp(c.workspace_min[i], c.workspace_max[i]);
        }
        let rotation = rotation_from_vector(&(w * dt_s)) * self.last.rotation;
        self.velocity = (position - self.last.position) / dt_s;
        self.angular_velocity = w;
        self.last = Pose::new(position, rotation);
        if cut || cut_v || cut_w {
            self.clamps += 1;
        }
        self.last
    }
}
