//! Scripted teachers, standing in for the person with the VR controller. A teacher watches the
//! robot, the object and the target; when the robot heads for a near-miss (the gripper low
//! within a hand's reach of the object but not over it, or the held object over the target
//! but off its place) it reacts after a delay, holds the button and moves its hand (the
//! device pose) against the error it sees, closing the loop on the robot's motion like a
//! person would (limited precision, hand tremor). Off by more than the fingers' clearance,
//! it keeps the gripper above the object's top (a finger would strike the object and push it
//! away); over the object but hovering above the depth it could close at, it pushes down.
//! Optionally it also works the controller's trigger ([`TeacherConfig::use_trigger`]). It
//! lets go once the critical moment has passed.
//!
//! Its output is the device sample a real controller streams, encoded as the 84-byte nudge
//! packet; it never writes actions. The packet goes through the same nudge filter as a
//! person's.

mod device;
mod seen;

pub use device::{DeviceSample, NUDGE_PACKET_LEN};
pub use seen::{PLACE_RADIUS, Seen, near_miss};

use super::scene::Scene;
use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// How the teacher behaves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeacherConfig {
    /// Delay between seeing a near-miss and pressing, s.
    pub reaction_s: f64,
    /// Standard deviation of the teacher's estimate of the error, m.
    pub precision: f64,
    /// Hand tremor amplitude, m, and frequency, Hz.
    pub tremor: f64,
    /// Tremor frequency, Hz.
    pub tremor_hz: f64,
    /// Hand speed per metre of seen error, 1/s (closing the loop on the robot's motion).
    pub gain: f64,
    /// Fastest hand motion, m/s.
    pub max_hand_speed: f64,
    /// Longest press while aligning the gripper or the object, s.
    pub max_press_s: f64,
    /// Device stream rate, Hz.
    pub rate_hz: f64,
    /// Where the hand rests, device frame, m.
    pub rest: Vector3<f64>,
    /// How far (horizontally) the gripper may be from the object for the teacher to take it
    /// for a near-miss of the grasp and correct it, m. (A held object is watched within
    /// [`PLACE_RADIUS`] of its target: farther, it is still on its way.)
    pub watch_radius: f64,
    /// Whether the teacher also uses the controller's gripper trigger while it corrects: it
    /// keeps the gripper open until the fingers are around the object and closes it then,
    /// and keeps it closed over the target until the object is over its place. Off by
    /// default, as the paper's nudges are pose corrections. With it the teacher rescues more
    /// often (the bundled pick-and-place policy's protocol conditions, `eval-paper --seed 1`:
    /// 30/40 against 14/40), but the adapter learns no more from such rollouts (its hard
    /// conditions 15/40 either way) and opens its gate over other cells' approaches (ID-30
    /// 117/300 against 140/300 without, the base's 125/300).
    pub use_trigger: bool,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            reaction_s: 0.3,
            precision: 0.001,
            tremor: 0.0005,
            tremor_hz: 9.0,
            gain: 3.0,
            max_hand_speed: 0.15,
            max_press_s: 4.0,
            rate_hz: 60.0,
            rest: Vector3::new(0.3, -0.3, 1.0),
            watch_radius: 0.12,
            use_trigger: false,
        }
    }
}

/// Where a corrected grasp is in its course.
#[derive(Clone, Copy, Debug, PartialEq)]
enum GraspStage {
    /// Moving the gripper over the object (and down to it), the gripper held open.
    Aligning,
    /// The trigger pulled: the fingers closing on the object.
    Closing { since_ns: u64 },
    /// The object held: the button kept until the lift has begun.
    Lifting { since_ns: u64, from_z: f64 },
}

/// One press of the button: when it began, which moment it corrects, the teacher's aiming
/// error for it, and where a corrected grasp is.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Press {
    since_ns: u64,
    grasping: bool,
    bias: Vector3<f64>,
    stage: GraspStage,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Watching,
    Reacting { since_ns: u64 },
    Pressing(Press),
    Letting { since_ns: u64 },
}

/// A scripted teacher for one task.
#[derive(Clone, Debug)]
pub struct Teacher {
    cfg: TeacherConfig,
    rng: StdRng,
    phase: Phase,
    hand: Vector3<f64>,
    trigger: Option<f64>,
    sequence: u32,
    next_ns: u64,
    last_ns: u64,
    presses: u32,
    last_tcp_z: Option<f64>,
    descent: f64,
}

/// Fingertips lower than this above the object's top strike it when moved sideways by more
/// than the clearance, m.
const LIFT_OVER: f64 = 0.01;

/// The gripper is stopped or nearly so vertically (a person sees it hover), m/s.
const HOVER_SPEED: f64 = 0.02;

impl Teacher {
    /// A teacher; its imprecision and tremor draw from `seed`.
    pub fn new(cfg: TeacherConfig, seed: u64) -> Self {
        Self {
            rng: StdRng::seed_from_u64(seed),
            phase: Phase::Watching,
            hand: cfg.rest,
            trigger: None,
            sequence: 0,
            next_ns: 0,
            last_ns: 0,
            presses: 0,
            last_tcp_z: None,
            descent: 0.0,
            cfg,
        }
    }

    /// How many times it pressed the button.
    pub fn presses(&self) -> u32 {
        self.presses
    }

    /// Whether the button is held now.
    pub fn pressing(&self) -> bool {
        matches!(self.phase, Phase::Pressing(_))
    }

    /// Whether what it sees calls for a correction: an error beyond the tolerance, or (before
    /// a grasp) the gripper hovering above the depth it could close at.
    fn wants(&self, seen: &Seen) -> bool {
        let hovering_high = seen.grasping
            && !seen.deep_enough
            && seen.height_error < 0.0
            && seen.height_error > -0.03
            && self.descent < HOVER_SPEED;
        !seen.aligned(&seen.error) || hovering_high
    }

    /// Watch the scene at `now_ns`; returns a device sample when one is due (at the stream rate).
    pub fn step(&mut self, now_ns: u64, scene: &Scene) -> Option<DeviceSample> {
        let dt = now_ns.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = now_ns;
        let z = scene.tcp().position.z;
        if let Some(z0) = self.last_tcp_z
            && dt > 0.0
        {
            // The descent speed a person perceives: smoothed over about 0.1 s.
            let k = (dt / 0.1).min(1.0);
            self.descent += ((z0 - z) / dt - self.descent) * k;
        }
        self.last_tcp_z = Some(z);
        let seen = near_miss(scene, self.cfg.watch_radius);
        let s = |ns: u64| ns as f64 * 1e-9;
        self.phase = match self.phase {
            Phase::Watching => match seen {
                Some(v) if self.wants(&v) => Phase::Reacting { since_ns: now_ns },
                _ => Phase::Watching,
            },
            Phase::Reacting { since_ns } => match seen {
                Some(v) if self.wants(&v) => {
                    if s(now_ns - since_ns) >= self.cfg.reaction_s {
                        self.presses += 1;
                        let bias =
                            Vector3::new(self.noise(), self.noise(), 0.0) * self.cfg.precision;
                        // The trigger from the first sample of a grasp correction: open.
                        self.trigger = (self.cfg.use_trigger && v.grasping).then_some(1.0);
                        Phase::Pressing(Press {
                            since_ns: now_ns,
                            grasping: v.grasping,
                            bias,
                            stage: GraspStage::Aligning,
                        })
                    } else {
                        Phase::Reacting { since_ns }
                    }
                }
                _ => Phase::Watching,
            },
            Phase::Pressing(press) => self.pressing_step(now_ns, dt, scene, seen, press),
            Phase::Letting { since_ns } => {
                // The hand drifts back to rest after the release.
                let k = (dt / 0.5).min(1.0);
                self.hand += (self.cfg.rest - self.hand) * k;
                if s(now_ns - since_ns) > 1.0 {
                    Phase::Watching
                } else {
                    Phase::Letting { since_ns }
                }
            }
        };
        if !self.pressing() {
            self.trigger = None;
        }
        if now_ns < self.next_ns {
            return None;
        }
        self.next_ns = now_ns + (1e9 / self.cfg.rate_hz) as u64;
        self.sequence = self.sequence.wrapping_add(1);
        let phase = s(now_ns) * self.cfg.tremor_hz * std::f64::consts::TAU;
        let tremor = Vector3::new(phase.sin(), (1.3 * phase).cos(), (0.7 * phase).sin())
            * self.cfg.tremor
            + Vector3::new(self.noise(), self.noise(), self.noise()) * (0.3 * self.cfg.tremor);
        let wobble = Vector3::new(self.noise(), self.noise(), self.noise()) * 0.003;
        Some(DeviceSample {
            button: self.pressing(),
            sequence: self.sequence,
            stamp_ns: now_ns,
            position: self.hand + tremor,
            rotation: UnitQuaternion::from_scaled_axis(wobble),
            gripper: self.trigger,
        })
    }

    /// One step with the button held: move the hand against the seen error (grasp: also down
    /// to the object once over it and hovering), work the trigger, and decide when to let go.
    fn pressing_step(
        &mut self,
        now_ns: u64,
        dt: f64,
        scene: &Scene,
        seen: Option<Seen>,
        press: Press,
    ) -> Phase {
        let s = |ns: u64| ns as f64 * 1e-9;
        let Press {
            since_ns,
            grasping,
            bias,
            stage,
        } = press;
        let letting = Phase::Letting { since_ns: now_ns };
        let keep = |stage| Phase::Pressing(Press { stage, ..press });
        let trigger = self.cfg.use_trigger;
        if !grasping {
            // Placement: steer the object over its place; keep the gripper closed until it is.
            let Some(v) = seen.filter(|v| !v.grasping) else {
                return letting;
            };
            if s(now_ns - since_ns) > self.cfg.max_press_s {
                return letting;
            }
            let seen_e = v.error + bias;
            self.steer(seen_e, dt);
            let aligned = v.aligned(&seen_e);
            self.trigger = (trigger && !aligned).then_some(0.0);
            return keep(GraspStage::Aligning);
        }
        match stage {
            GraspStage::Aligning => {
                let Some(v) = seen.filter(|v| v.grasping) else {
                    return letting;
                };
                if s(now_ns - since_ns) > self.cfg.max_press_s {
                    return letting;
                }
                let mut seen_e = v.error + bias;
                let over = v.aligned(&seen_e);
                if v.above_top < LIFT_OVER && v.strikes(&seen_e) {
                    // Off by more than the fingers' clearance: not down beside the object
                    // (a finger would strike it and push it away) but over its top until
                    // the gripper is over it, as a person would hold it.
                    seen_e.z = 2.0 * LIFT_OVER - v.above_top;
                } else if over && !v.deep_enough && self.descent < HOVER_SPEED {
                    // Over the object and hovering above the depth it could close at: down.
                    seen_e.z = v.height_error;
                }
                self.steer(seen_e, dt);
                if !trigger {
                    return keep(GraspStage::Aligning);
                }
                if over && v.deep_enough {
                    self.trigger = Some(0.0);
                    keep(GraspStage::Closing { since_ns: now_ns })
                } else {
                    self.trigger = Some(1.0);
                    keep(GraspStage::Aligning)
                }
            }
            GraspStage::Closing { since_ns: closing } => {
                self.trigger = Some(0.0);
                if scene.holding() {
                    let from_z = scene.tcp().position.z;
                    keep(GraspStage::Lifting {
                        since_ns: now_ns,
                        from_z,
                    })
                } else if s(now_ns - closing) > 1.0 {
                    letting
                } else {
                    keep(stage)
                }
            }
            GraspStage::Lifting {
                since_ns: lifting,
                from_z,
            } => {
                self.trigger = Some(0.0);
                let lifted = scene.tcp().position.z > from_z + 0.04;
                if lifted || s(now_ns - lifting) > 1.5 || !scene.holding() {
                    letting
                } else {
                    keep(stage)
                }
            }
        }
    }

    /// Moves the hand at the configured gain against the seen error `seen_e`, no faster
    /// than the fastest hand motion.
    fn steer(&mut self, seen_e: Vector3<f64>, dt: f64) {
        let mut v = seen_e * self.cfg.gain;
        if v.norm() > self.cfg.max_hand_speed {
            v *= self.cfg.max_hand_speed / v.norm();
        }
        self.hand += v * dt;
    }

    fn noise(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }
}
