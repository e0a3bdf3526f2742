//! Pacing the chunk clock to what the robot may do.
//!
//! A policy trained on fast demonstrations asks for motions faster than the envelope allows.
//! Indexed by wall time, its target then runs ahead of the robot, and the command, trailing
//! it, cuts every corner on the way: the robot leaves the policy's path. Paced, the chunk's
//! rows are read on a clock of their own that slows wherever the target would move faster
//! than [`PaceLimit`]: the target keeps the policy's path (its positions, rotations and the
//! gripper's moments along it) and only takes longer over it, so the command can follow it.
//! Row `k` of a chunk is then due when the chunk clock, not the wall clock, reaches it.
//!
//! Each cycle the rate is the largest at which the target keeps to the limits: speed,
//! speed gained per cycle, the velocity's turn per cycle, and the speed from which it can
//! still slow for the turns of the chunk's rows ahead ([`PaceLimit::braking_speed`]). A new
//! chunk takes over from the point of its path nearest the target ([`ActiveChunk::anchor`]).
//! Everything here is a few vector operations per cycle, with no allocation.

use nalgebra::Vector3;
use shm_types::dims::ACTION_PERIOD_NS;
use shm_types::pose::rotation_to_vector;
use shm_types::{Action, Pose};

use super::ActiveChunk;
use crate::envelope::EnvelopeConfig;

/// The change of velocity the paced target may make at a row where its path turns, m/s: the
/// trajectory generator absorbs it within about a millimetre. At a right angle the target
/// slows to 35 mm/s.
pub const TURN_VELOCITY_CHANGE: f64 = 0.05;

/// Metres a radian of rotation counts as when a chunk is anchored to the target.
pub const ANCHOR_M_PER_RAD: f64 = 0.1;

/// The slowest the chunk clock runs, as a fraction of the wall clock: a target that jumps (a
/// seam with no blend) is crossed in a bounded time instead of approached ever more slowly.
pub const MIN_RATE: f64 = 0.05;

/// The speeds the paced target keeps to, and how fast it may gain speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaceLimit {
    /// Linear speed, m/s (> 0).
    pub speed: f64,
    /// Angular speed, rad/s (> 0).
    pub angular_speed: f64,
    /// Linear acceleration along the path, m/s² (> 0).
    pub acceleration: f64,
    /// Angular acceleration, rad/s² (> 0).
    pub angular_acceleration: f64,
}

/// The target's velocities over the last paced interval.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PacedSpeed {
    /// Linear velocity, m/s.
    pub velocity: Vector3<f64>,
    /// Angular speed, rad/s.
    pub angular: f64,
}

impl PaceLimit {
    /// `fraction` of the envelope's speeds and accelerations; `None` (unpaced) for a
    /// fraction of 0.
    pub fn from_envelope(fraction: f64, envelope: &EnvelopeConfig) -> Option<Self> {
        (fraction > 0.0).then_some(Self {
            speed: fraction * envelope.max_speed,
            angular_speed: fraction * envelope.max_angular_speed,
            acceleration: fraction * envelope.max_acceleration,
            angular_acceleration: fraction * envelope.max_angular_acceleration,
        })
    }

    /// The rate (in `[MIN_RATE, 1]`) at which the chunk clock may run for the next `dt_s`,
    /// given the target now (`from`), where it would be after `dt_s` at the wall clock's rate
    /// (`to`) and its velocities over the last interval: the largest rate at which neither
    /// speed exceeds its limit, the angular speed grows no faster than its acceleration
    /// allows, and the linear velocity changes (gains speed or turns) no faster than its
    /// acceleration allows (`turn_cap`), assuming the target moves uniformly over the
    /// interval. Returns the rate and the velocities it gives.
    ///
    /// `brake` caps the linear speed further: the speed from which the target can still slow
    /// for the turns ahead ([`Self::braking_speed`]).
    pub fn rate(
        &self,
        from: &Action,
        to: &Action,
        dt_s: f64,
        last: PacedSpeed,
        brake: f64,
    ) -> (f64, PacedSpeed) {
        if dt_s <= 0.0 {
            return (1.0, last);
        }
        let step = to.pose.position - from.pose.position;
        let distance = step.norm();
        let angle = rotation_to_vector(&(to.pose.rotation * from.pose.rotation.inverse())).norm();
        let linear_cap = self.speed.min(brake.max(0.0)) * dt_s;
        let angular_cap = self
            .angular_speed
            .min(last.angular + self.angular_acceleration * dt_s)
            * dt_s;
        let mut rate: f64 = 1.0;
        if distance * rate > linear_cap {
            rate = linear_cap / distance;
        }
        if angle * rate > angular_cap {
            rate = angular_cap / angle;
        }
        rate = rate.min(turn_cap(
            &(step / dt_s),
            &last.velocity,
            self.acceleration * dt_s,
        ));
        let rate = if rate.is_finite() {
            rate.clamp(MIN_RATE, 1.0)
        } else {
            1.0
        };
        let speed = PacedSpeed {
            velocity: step * (rate / dt_s),
            angular: rate * angle / dt_s,
        };
        (rate, speed)
    }

    /// The largest speed at `position`, on the segment of `chunk` from row `k`, from which
    /// the target can slow at the acceleration limit to what each turn of the chunk's path
    /// ahead allows (a velocity change of [`TURN_VELOCITY_CHANGE`] at the row). The chunk's
    /// last row is no stop: a new chunk takes over before it. No allocation.
    pub fn braking_speed(&self, chunk: &ActiveChunk, k: usize, position: &Vector3<f64>) -> f64 {
        let rows = &chunk.actions;
        let mut cap = f64::INFINITY;
        if k + 1 >= rows.len() {
            return cap;
        }
        let mut distance = (rows[k + 1].pose.position - position).norm();
        for j in k + 1..rows.len() - 1 {
            let before = rows[j].pose.position - rows[j - 1].pose.position;
            let after = rows[j + 1].pose.position - rows[j].pose.position;
            let (nb, na) = (before.norm(), after.norm());
            if nb > 1e-9 {
                // |v·û_after − v·û_before| = 2 v sin(θ/2) = v √(2 − 2 cos θ); a path that
                // stops at row j loses all of v there.
                let change = if na > 1e-9 {
                    (2.0 - 2.0 * before.dot(&after) / (nb * na)).max(0.0).sqrt()
                } else {
                    1.0
                };
                if change > 1e-9 {
                    let at_turn = TURN_VELOCITY_CHANGE / change;
                    cap = cap.min((at_turn * at_turn + 2.0 * self.acceleration * distance).sqrt());
                }
            }
            distance += na;
            if distance > self.speed * self.speed / self.acceleration {
                // Farther than the distance to stop from full speed: no turn beyond binds.
                break;
            }
        }
        cap
    }
}

/// The largest rate `r` at which the target's velocity `r · u` (`u`: its velocity at the wall
/// clock's rate) differs from the last one, `v`, by at most `reach` (the acceleration limit
/// times the cycle): the velocity turns no faster than the robot may. Where no rate reaches
/// (a turn too sharp at this speed) the rate whose velocity comes closest, `u·v / |u|²`.
fn turn_cap(u: &Vector3<f64>, v: &Vector3<f64>, reach: f64) -> f64 {
    let uu = u.norm_squared();
    if uu <= 0.0 {
        return f64::INFINITY;
    }
    let uv = u.dot(v);
    // |r u − v|² ≤ reach²  ⇔  uu r² − 2 uv r + |v|² − reach² ≤ 0.
    let disc = uv * uv - uu * (v.norm_squared() - reach * reach);
    if disc >= 0.0 {
        (uv + disc.sqrt()) / uu
    } else {
        uv / uu
    }
}

/// The point of the segment `a → b` (position linear, rotation vector relative to `target`
/// linearised) nearest `target`, as the segment's parameter in `[0, 1]`, and its squared
/// distance (rotation weighted by [`ANCHOR_M_PER_RAD`]).
fn nearest_on_segment(a: &Pose, b: &Pose, target: &Pose) -> (f64, f64) {
    let w = ANCHOR_M_PER_RAD;
    let inv = target.rotation.inverse();
    let e0: Vector3<f64> = a.position - target.position;
    let r0 = rotation_to_vector(&(a.rotation * inv)) * w;
    let dp = b.position - a.position;
    let dr = rotation_to_vector(&(b.rotation * inv)) * w - r0;
    let den = dp.norm_squared() + dr.norm_squared();
    let s = if den > 0.0 {
        (-(e0.dot(&dp) + r0.dot(&dr)) / den).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let cost = (e0 + dp * s).norm_squared() + (r0 + dr * s).norm_squared();
    (s, cost)
}

impl ActiveChunk {
    /// Re-times a chunk taking over on a paced clock at `clock_ns`: it runs on from the point
    /// of its path through rows `0 ..= first` nearest `target` (the target as it stands)
    /// instead of from row `first`. The policy set `first` from the wall clock, assuming the
    /// robot had kept its pace since the observation; paced, the target is behind that, on
    /// the way the policy planned from the observation, so the chunk continues from where the
    /// target is rather than from where the policy expected it. No allocation.
    pub fn anchor(&mut self, target: &Pose, clock_ns: u64) {
        let mut best = (f64::INFINITY, self.first, 0.0);
        for k in 0..self.first {
            let (s, cost) =
                nearest_on_segment(&self.actions[k].pose, &self.actions[k + 1].pose, target);
            if cost.is_finite() && cost < best.0 {
                best = (cost, k, s);
            }
        }
        let (_, k, s) = best;
        // Nearest at row `first` itself: the target is where the policy expected, or past
        // it; the wall clock's timing stands.
        if k == self.first || (k + 1 == self.first && s >= 1.0) {
            return;
        }
        self.first = k;
        self.start_ns = clock_ns.saturating_sub((s * ACTION_PERIOD_NS as f64) as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use shm_types::Pose;

    fn at(x: f64, yaw: f64) -> Action {
        Action::new(
            Pose::new(
                Vector3::new(x, 0.0, 0.3),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            ),
            0.0,
        )
    }

    const LIMIT: PaceLimit = PaceLimit {
        speed: 0.2,
        angular_speed: 1.0,
        acceleration: 1.0,
        angular_acceleration: 5.0,
    };

    /// At the speed limits, moving along +x: only the speeds bind.
    const MOVING: PacedSpeed = PacedSpeed {
        velocity: Vector3::new(0.2, 0.0, 0.0),
        angular: 1.0,
    };

    /// The rate over one 8 ms cycle from the origin to `to`, no turn ahead.
    fn rate_from_origin(to: &Action, last: PacedSpeed) -> (f64, PacedSpeed) {
        LIMIT.rate(&at(0.0, 0.0), to, 0.008, last, f64::INFINITY)
    }

    #[test]
    fn a_slow_target_keeps_the_wall_clock() {
        // 0.1 m/s and 0.5 rad/s over 8 ms.
        let (r, v) = rate_from_origin(&at(0.0008, 0.004), MOVING);
        assert_eq!(r, 1.0);
        assert!((v.velocity.norm() - 0.1).abs() < 1e-12 && (v.angular - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_fast_target_is_slowed_to_the_limit() {
        // 0.8 m/s asked: a quarter of the rate.
        let (r, v) = rate_from_origin(&at(0.0064, 0.0), MOVING);
        assert!((r - 0.25).abs() < 1e-12, "{r}");
        assert!((v.velocity.norm() - 0.2).abs() < 1e-12);
        // 4 rad/s asked: the rotation binds.
        let (r, _) = rate_from_origin(&at(0.0008, 0.032), MOVING);
        assert!((r - 0.25).abs() < 1e-9, "{r}");
    }

    #[test]
    fn a_target_at_rest_gains_speed_at_the_acceleration_limit() {
        // 0.1 m/s asked from rest: 1 m/s² allows 0.008 m/s after one 8 ms cycle.
        let (r, v) = rate_from_origin(&at(0.0008, 0.0), PacedSpeed::default());
        assert!((r - 0.08).abs() < 1e-12, "{r}");
        assert!((v.velocity.norm() - 0.008).abs() < 1e-12);
        // And from there 0.016 m/s.
        let (_, v) = rate_from_origin(&at(0.0008, 0.0), v);
        assert!((v.velocity.norm() - 0.016).abs() < 1e-12);
    }

    #[test]
    fn a_right_angle_at_speed_is_taken_at_the_minimum_rate() {
        // Moving +x at 0.2 m/s, asked to go +y at 0.1 m/s: no rate turns the velocity within
        // 1 m/s² · 8 ms; the closest is to stop.
        let to = Action::new(
            Pose::new(
                Vector3::new(0.0, 0.0008, 0.3),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0),
            ),
            0.0,
        );
        let (r, _) = rate_from_origin(&to, MOVING);
        assert_eq!(r, MIN_RATE);
        // Straight on, the same step keeps the wall clock.
        let (r, _) = rate_from_origin(&at(0.0008, 0.0), MOVING);
        assert!((r - 1.0).abs() < 1e-12);
    }

    /// A chunk whose row `k` lies at `position(k)`, row `first` due at `start_ns`.
    fn chunk_through(
        start_ns: u64,
        first: usize,
        position: impl Fn(usize) -> Vector3<f64>,
    ) -> ActiveChunk {
        let mut actions = [at(0.0, 0.0); shm_types::dims::H_PRED];
        for (k, a) in actions.iter_mut().enumerate() {
            a.pose.position = position(k);
        }
        ActiveChunk {
            seq: 1,
            start_ns,
            first,
            actions,
        }
    }

    #[test]
    fn a_turn_ahead_caps_the_speed_to_what_braking_allows() {
        // Rows 1 cm apart along +x to row 5, then along +y: the turn at row 5.
        let chunk = chunk_through(0, 0, |k| {
            if k <= 5 {
                Vector3::new(0.01 * k as f64, 0.0, 0.3)
            } else {
                Vector3::new(0.05, 0.01 * (k - 5) as f64, 0.3)
            }
        });
        // Right at the turn: its own speed, 0.05 / √2 m/s.
        let at_turn = LIMIT.braking_speed(&chunk, 4, &Vector3::new(0.05, 0.0, 0.3));
        assert!((at_turn - 0.05 / 2f64.sqrt()).abs() < 1e-9, "{at_turn}");
        // 1 cm before it: √(v² + 2 a d).
        let before = LIMIT.braking_speed(&chunk, 4, &Vector3::new(0.04, 0.0, 0.3));
        let expected = (0.05f64 * 0.05 / 2.0 + 2.0 * 1.0 * 0.01).sqrt();
        assert!((before - expected).abs() < 1e-9, "{before}");
    }

    #[test]
    fn a_chunk_is_anchored_where_its_path_passes_the_target() {
        let chunk = chunk_through(5_000_000_000, 4, |k| {
            Vector3::new(0.01 * k as f64, 0.0, 0.3)
        });
        // The target halfway between rows 1 and 2: the chunk runs on from there.
        let mut anchored = chunk;
        anchored.anchor(&at(0.015, 0.0).pose, 7_000_000_000);
        assert_eq!(anchored.first, 1);
        // (to the nanosecond: the segment's parameter is a float)
        let start = 7_000_000_000 - ACTION_PERIOD_NS / 2;
        assert!(
            anchored.start_ns.abs_diff(start) <= 1,
            "{}",
            anchored.start_ns
        );
        let here = anchored.at(7_000_000_000);
        assert!((here.pose.position.x - 0.015).abs() < 1e-9);
        // A target at or past row `first` leaves the wall clock's timing.
        let mut ahead = chunk;
        ahead.anchor(&at(0.08, 0.0).pose, 7_000_000_000);
        assert_eq!((ahead.first, ahead.start_ns), (4, 5_000_000_000));
    }

    #[test]
    fn a_jump_is_crossed_at_the_minimum_rate() {
        let (r, _) = rate_from_origin(&at(5.0, 0.0), MOVING);
        assert_eq!(r, MIN_RATE);
        let (r, _) = LIMIT.rate(&at(0.0, 0.0), &at(0.0, 0.0), 0.0, MOVING, f64::INFINITY);
        assert_eq!(r, 1.0);
    }
}
