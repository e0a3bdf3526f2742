//! The online trajectory generator between the corrected target and the safety envelope.
//!
//! The 125 Hz reference (`a_corr`: the chunk's 10 Hz actions interpolated, blended across
//! seams, moved by the nudge offset) is continuous but its velocity jumps at every action, at
//! every seam and whenever the offset moves. Sent raw, those jumps ask for accelerations the
//! envelope then cuts, so the robot would run the envelope's clamped path instead of the
//! policy's. The generator turns the reference into a command that respects the envelope's
//! limits *by construction*, scaled by [`TrajectoryConfig::limit_fraction`] so round-off never
//! reaches them, and tracks it closely:
//!
//! - a position loop asks for the reference's own velocity (feed-forward, finite-differenced
//!   from the reference) plus a correction towards it, `k_p · e`, capped at the speed from
//!   which the error can still be closed without overshoot at half the acceleration limit,
//!   `√(a · |e|)`;
//! - a velocity loop moves the command's velocity towards that, `Δv = k_v · (v* − v) · dt`,
//!   with `|Δv| ≤ a_max · dt` and `|v| ≤ v_max` (projecting onto the speed ball never increases
//!   the change, so both limits hold together);
//! - the same in rotation, with rotation vectors in the base frame.
//!
//! With feed-forward a reference moving at constant velocity is followed exactly; an
//! accelerating one lags by about `a / (k_p · k_v)` (1.7 mm at 1 m/s² with the defaults). A
//! reference outside the workspace box is followed to the box's wall (and counted in
//! [`Trajectory::outside_box`]), so the command brakes at the wall; what it overshoots there
//! (0.4 mm arriving at 10 cm/s) the envelope cuts.
//! The envelope stays behind it as the safety net; it fires only when the generator is
//! configured past the envelope or something upstream is wrong.
//!
//! No allocation, no IO: state is a pose and two velocities.

use nalgebra::{UnitQuaternion, Vector3};
use shm_types::Pose;
use shm_types::pose::{rotation_from_vector, rotation_to_vector};

use crate::envelope::{EnvelopeConfig, cap_norm};

/// Generator parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Fraction of the envelope's speed and acceleration limits the generator plans with
    /// (0 < f ≤ 1); below 1 so the envelope, checking the same limits, never cuts a command.
    pub limit_fraction: f64,
    /// Position loop gain k_p, 1/s.
    pub position_gain: f64,
    /// Velocity loop gain k_v, 1/s (about 4 k_p for a critically damped response; k_v · dt
    /// must stay below 1 at the 8 ms cycle).
    pub velocity_gain: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            limit_fraction: 0.9,
            position_gain: 12.0,
            velocity_gain: 48.0,
        }
    }
}

impl TrajectoryConfig {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), String> {
        let f = self.limit_fraction;
        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
            return Err(format!(
                "trajectory.limit_fraction must be in (0, 1], got {f}"
            ));
        }
        let kp = self.position_gain;
        if !(kp.is_finite() && kp > 0.0) {
            return Err(format!(
                "trajectory.position_gain must be finite and > 0, got {kp}"
            ));
        }
        let kv = self.velocity_gain;
        // 125 Hz: k_v · 0.008 s < 1, or the velocity loop overshoots its own target.
        if !(kv.is_finite() && kv > 0.0 && kv < 125.0) {
            return Err(format!(
                "trajectory.velocity_gain must be in (0, 125) 1/s, got {kv}"
            ));
        }
        Ok(())
    }
}

/// Limits of one loop (linear or angular).
#[derive(Clone, Copy, Debug)]
struct Limits {
    speed: f64,
    acceleration: f64,
}

/// One cycle of the two loops for one quantity: the new velocity, and whether the
/// acceleration limit was reached.
fn track(
    error: Vector3<f64>,
    reference_velocity: Vector3<f64>,
    velocity: Vector3<f64>,
    gains: (f64, f64),
    limits: Limits,
    dt: f64,
) -> (Vector3<f64>, bool) {
    let (kp, kv) = gains;
    let e = error.norm();
    let closing = if e > 0.0 {
        let speed = (kp * e).min((limits.acceleration * e).sqrt());
        error * (speed / e)
    } else {
        Vector3::zeros()
    };
    let wanted = cap_norm(
        cap_norm(reference_velocity, limits.speed) + closing,
        limits.speed,
    );
    let dv = (wanted - velocity) * (kv * dt);
    let dv_max = limits.acceleration * dt;
    let limited = dv.norm() > dv_max;
    (
        cap_norm(velocity + cap_norm(dv, dv_max), limits.speed),
        limited,
    )
}

/// The generator's state.
#[derive(Clone, Debug)]
pub struct Trajectory {
    config: TrajectoryConfig,
    linear: Limits,
    angular: Limits,
    workspace_min: Vector3<f64>,
    workspace_max: Vector3<f64>,
    pose: Pose,
    velocity: Vector3<f64>,
    angular_velocity: Vector3<f64>,
    last_reference: Pose,
    /// Cycles in which the acceleration limit shaped the command (the reference asked for
    /// more): a measure of how far the reference is from what the robot may do.
    pub limited: u64,
    /// References that were not finite (the last finite reference was held instead).
    pub refused: u64,
    /// References outside the workspace box (followed to its wall).
    pub outside_box: u64,
}

impl Trajectory {
    /// A generator at rest at `start` (the measured pose), planning within `envelope`'s
    /// limits scaled by the configured fraction.
    pub fn new(config: TrajectoryConfig, envelope: &EnvelopeConfig, start: Pose) -> Self {
        let f = config.limit_fraction;
        Self {
            config,
            linear: Limits {
                speed: f * envelope.max_speed,
                acceleration: f * envelope.max_acceleration,
            },
            angular: Limits {
                speed: f * envelope.max_angular_speed,
                acceleration: f * envelope.max_angular_acceleration,
            },
            workspace_min: Vector3::from(envelope.workspace_min),
            workspace_max: Vector3::from(envelope.workspace_max),
            pose: start,
            velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            last_reference: start,
            limited: 0,
            refused: 0,
            outside_box: 0,
        }
    }

    /// The command for a cycle of `dt_s` following `reference`. A reference that is not
    /// finite counts as the last finite one, standing still; one outside the workspace
    /// box as its nearest point inside. Every error is then bounded (by the box and by π), so
    /// the command is finite whatever comes in.
    pub fn next(&mut self, reference: &Pose, dt_s: f64) -> Pose {
        let mut reference = if reference.is_finite() {
            *reference
        } else {
            self.refused += 1;
            self.last_reference
        };
        let inside = reference.position.zip_zip_map(
            &self.workspace_min,
            &self.workspace_max,
            |p, lo, hi| p.clamp(lo, hi),
        );
        if inside != reference.position {
            self.outside_box += 1;
            reference.position = inside;
        }
        let gains = (self.config.position_gain, self.config.velocity_gain);
        let ref_v = (reference.position - self.last_reference.position) / dt_s;
        // Errors are taken one cycle back (the last reference against the last command), so a
        // command moving at the feed-forward velocity lands on this cycle's reference.
        let (v, lim_v) = track(
            self.last_reference.position - self.pose.position,
            ref_v,
            self.velocity,
            gains,
            self.linear,
            dt_s,
        );
        let ref_w =
            rotation_to_vector(&(reference.rotation * self.last_reference.rotation.inverse()))
                / dt_s;
        let err_r =
            rotation_to_vector(&(self.last_reference.rotation * self.pose.rotation.inverse()));
        let (w, lim_w) = track(
            err_r,
            ref_w,
            self.angular_velocity,
            gains,
            self.angular,
            dt_s,
        );
        let next = Pose::new(
            self.pose.position + v * dt_s,
            UnitQuaternion::new_normalize(
                (rotation_from_vector(&(w * dt_s)) * self.pose.rotation).into_inner(),
            ),
        );
        self.last_reference = reference;
        if next.is_finite() {
            self.velocity = v;
            self.angular_velocity = w;
            self.pose = next;
        } else {
            // Unreachable with finite, bounded errors; kept so a NaN can never stick.
            self.refused += 1;
            self.velocity = Vector3::zeros();
            self.angular_velocity = Vector3::zeros();
        }
        if lim_v || lim_w {
            self.limited += 1;
        }
        self.pose
    }
}
