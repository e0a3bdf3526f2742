//! Keyframe trajectories: poses and gripper commands at times, joined by minimum-jerk
//! segments (position interpolated, rotation slerped).
//!
//! A trajectory started with [`Trajectory::start_within`] never asks more of the robot than
//! its [`MotionLimits`] allow: [`Trajectory::to`] lengthens a segment whose minimum-jerk
//! profile would pass the speed or acceleration limit (linear or angular). Demonstrations
//! planned this way are paths the robot's envelope lets it execute as planned.

use shm_types::action::Action;
use shm_types::pose::Pose;

/// Speed and acceleration limits of the TCP, linear and angular.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    /// Linear speed, m/s.
    pub speed: f64,
    /// Linear acceleration, m/s².
    pub acceleration: f64,
    /// Angular speed, rad/s.
    pub angular_speed: f64,
    /// Angular acceleration, rad/s².
    pub angular_acceleration: f64,
}

impl MotionLimits {
    /// What the scripted experts plan within: the speeds of the control loop's default safety
    /// envelope (0.25 m/s, 1 rad/s) times its trajectory generator's default limit fraction
    /// (0.9), and half the accelerations that gives (of 1.5 m/s², 6 rad/s²). A chunk's 10 Hz
    /// rows are joined by straight lines, so its velocity steps by `a · 0.1 s` at every row,
    /// and the generator, itself held to its acceleration limit, lags a step by about its
    /// square over twice that limit: at the full limit up to 7 mm, at half of it under 2 mm.
    pub const ROBOT: Self = Self {
        speed: 0.225,
        acceleration: 0.675,
        angular_speed: 0.9,
        angular_acceleration: 2.7,
    };

    /// No limit: segments keep the durations they are given.
    pub const NONE: Self = Self {
        speed: f64::INFINITY,
        acceleration: f64::INFINITY,
        angular_speed: f64::INFINITY,
        angular_acceleration: f64::INFINITY,
    };

    /// The shortest duration of a minimum-jerk move over `distance` m and `angle` rad within
    /// these limits, s. The profile's peak speed is 15/8 of its mean and its peak acceleration
    /// 10/√3 · distance / duration².
    pub fn min_duration(&self, distance: f64, angle: f64) -> f64 {
        let by = |d: f64, v: f64, a: f64| -> f64 {
            let d = d.abs();
            (PEAK_SPEED * d / v).max((PEAK_ACCELERATION * d / a).sqrt())
        };
        by(distance, self.speed, self.acceleration).max(by(
            angle,
            self.angular_speed,
            self.angular_acceleration,
        ))
    }
}

/// Peak speed of the minimum-jerk profile over its mean speed.
const PEAK_SPEED: f64 = 15.0 / 8.0;
/// Peak acceleration of the minimum-jerk profile times duration² over distance (10/√3).
const PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;

/// One keyframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    /// Time from the trajectory's start, s.
    pub t: f64,
    /// TCP pose.
    pub pose: Pose,
    /// Gripper command (0 closed … 1 open), held over the whole segment that ends here.
    pub gripper: f64,
}

/// A keyframe trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    frames: Vec<Keyframe>,
    limits: MotionLimits,
}

/// The minimum-jerk profile on τ ∈ [0, 1].
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

impl Trajectory {
    /// Starts at `pose` with gripper `gripper` at t = 0; segments keep the durations given.
    pub fn start(pose: Pose, gripper: f64) -> Self {
        Self::start_within(pose, gripper, MotionLimits::NONE)
    }

    /// Starts at `pose` with gripper `gripper` at t = 0, planning within `limits`.
    pub fn start_within(pose: Pose, gripper: f64, limits: MotionLimits) -> Self {
        Self {
            frames: vec![Keyframe {
                t: 0.0,
                pose,
                gripper,
            }],
            limits,
        }
    }

    /// The limits segments are planned within.
    pub fn limits(&self) -> MotionLimits {
        self.limits
    }

    /// Append a segment of `duration` s to `pose` with `gripper`, lengthened where the limits
    /// need more time.
    pub fn to(&mut self, pose: Pose, gripper: f64, duration: f64) -> &mut Self {
        let from = self.last().pose;
        let distance = (pose.position - from.position).norm();
        let angle = from.rotation.angle_to(&pose.rotation);
        let needed = self.limits().min_duration(distance, angle);
        let t = self.duration() + duration.max(0.0).max(needed);
        self.frames.push(Keyframe { t, pose, gripper });
        self
    }

    /// Stay at the last pose for `duration` s with gripper `gripper`.
    pub fn hold(&mut self, gripper: f64, duration: f64) -> &mut Self {
        let pose = self.last().pose;
        self.to(pose, gripper, duration)
    }

    /// The last keyframe.
    pub fn last(&self) -> &Keyframe {
        self.frames
            .last()
            .expect("a trajectory has a start keyframe")
    }

    /// The keyframes.
    pub fn frames(&self) -> &[Keyframe] {
        &self.frames
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.last().t
    }

    /// The action at time `t` s (clamped to the trajectory).
    pub fn sample(&self, t: f64) -> Action {
        let f = &self.frames;
        if t <= f[0].t {
            return Action::new(f[0].pose, f[0].gripper);
        }
        let k = f.partition_point(|k| k.t < t).min(f.len() - 1);
        let (a, b) = (&f[k - 1], &f[k]);
        let span = b.t - a.t;
        let s = if span <= 0.0 {
            1.0
        } else {
            min_jerk((t - a.t) / span)
        };
        let position = a.pose.position.lerp(&b.pose.position, s);
        let rotation = a
            .pose
            .rotation
            .try_slerp(&b.pose.rotation, s, 1e-9)
            .unwrap_or(b.pose.rotation);
        Action::new(Pose::new(position, rotation), b.gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// Largest linear and angular speed of `tr` sampled every `dt` s.
    fn peak_speeds(tr: &Trajectory, dt: f64) -> (f64, f64) {
        let n = (tr.duration() / dt).ceil() as usize;
        let mut peak = (0.0f64, 0.0f64);
        for k in 0..n {
            let (a, b) = (tr.sample(k as f64 * dt), tr.sample((k + 1) as f64 * dt));
            let v = (b.pose.position - a.pose.position).norm() / dt;
            let w = a.pose.rotation.angle_to(&b.pose.rotation) / dt;
            peak = (peak.0.max(v), peak.1.max(w));
        }
        peak
    }

    #[test]
    fn a_segment_too_fast_for_the_limits_is_lengthened_and_one_within_them_is_kept() {
        let start = Pose::new(Vector3::new(0.0, -0.6, 0.3), UnitQuaternion::identity());
        let far = Pose::new(
            Vector3::new(0.4, -0.6, 0.3),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.5),
        );
        let mut fast = Trajectory::start_within(start, 1.0, MotionLimits::ROBOT);
        fast.to(far, 1.0, 0.5);
        let (v, w) = peak_speeds(&fast, 1e-3);
        let l = MotionLimits::ROBOT;
        assert!(fast.duration() > 0.5);
        assert!(v <= l.speed * 1.001, "{v} m/s");
        assert!(w <= l.angular_speed * 1.001, "{w} rad/s");
        // The binding limit is reached, not undershot by a margin.
        assert!(
            v >= l.speed * 0.99 || w >= l.angular_speed * 0.99,
            "{v} {w}"
        );

        let mut slow = Trajectory::start_within(start, 1.0, MotionLimits::ROBOT);
        slow.to(far, 1.0, 20.0);
        assert_eq!(slow.duration(), 20.0);

        let mut unlimited = Trajectory::start(start, 1.0);
        unlimited.to(far, 1.0, 0.5);
        assert_eq!(unlimited.duration(), 0.5);
    }

    #[test]
    fn short_moves_are_bound_by_acceleration() {
        let l = MotionLimits::ROBOT;
        let d = 0.002;
        let t = l.min_duration(d, 0.0);
        assert!((t - (PEAK_ACCELERATION * d / l.acceleration).sqrt()).abs() < 1e-12);
        assert!(t > PEAK_SPEED * d / l.speed);
    }
}
