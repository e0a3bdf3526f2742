//! Keyframe trajectories: poses and gripper commands at times, joined by minimum-jerk
//! segments (position interpolated, rotation slerped).

use shm_types::action::Action;
use shm_types::pose::Pose;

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
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    frames: Vec<Keyframe>,
}

/// The minimum-jerk profile on τ ∈ [0, 1].
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

impl Trajectory {
    /// Starts at `pose` with gripper `gripper` at t = 0.
    pub fn start(pose: Pose, gripper: f64) -> Self {
        Self {
            frames: vec![Keyframe {
                t: 0.0,
                pose,
                gripper,
            }],
        }
    }

    /// Append a segment of `duration` s to `pose` with `gripper`.
    pub fn to(&mut self, pose: Pose, gripper: f64, duration: f64) -> &mut Self {
        let t = self.duration() + duration.max(0.0);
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
