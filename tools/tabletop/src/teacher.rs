//! Scripted teachers, standing in for the person with the VR controller. A teacher watches the
//! robot and the true object pose; when the robot heads for a near-miss (the grasp point or
//! the placement off by more than half the task's tolerance) it reacts after a delay, holds
//! the button and moves its hand (the device pose) in the direction of the true error, closing
//! the loop on what it sees like a person would (limited precision, hand tremor), then lets go
//! once the critical moment has passed.
//!
//! Its output is the device sample a real controller streams, encoded as the 84-byte nudge
//! packet; it never writes actions. The packet goes through the same nudge filter as a
//! person's.

use super::contact::{object_centre, pour_lip};
use super::scene::Scene;
use super::task::{TARGET_POSITION, TaskKind};
use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Size of a nudge packet, bytes.
pub const NUDGE_PACKET_LEN: usize = 84;

/// A device sample: what a VR controller streams.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeviceSample {
    /// The correction button is held.
    pub button: bool,
    /// Sender's sequence number.
    pub sequence: u32,
    /// Sender's stamp, ns.
    pub stamp_ns: u64,
    /// Device position, m (the device frame is calibrated to the robot base frame).
    pub position: Vector3<f64>,
    /// Device orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Gripper override, if any.
    pub gripper: Option<f64>,
}

impl DeviceSample {
    /// The nudge packet (little-endian: magic `FCNG`, u16 version 1, u16 flags (bit 0 button,
    /// bit 1 gripper valid), u32 sequence, u64 stamp, f64×3 position, f64×4 quaternion w x y z,
    /// f64 gripper).
    pub fn to_packet(&self) -> [u8; NUDGE_PACKET_LEN] {
        let mut out = [0u8; NUDGE_PACKET_LEN];
        let flags = u16::from(self.button) | (u16::from(self.gripper.is_some()) << 1);
        out[0..4].copy_from_slice(b"FCNG");
        out[4..6].copy_from_slice(&1u16.to_le_bytes());
        out[6..8].copy_from_slice(&flags.to_le_bytes());
        out[8..12].copy_from_slice(&self.sequence.to_le_bytes());
        out[12..20].copy_from_slice(&self.stamp_ns.to_le_bytes());
        let q = self.rotation.quaternion();
        let floats = [
            self.position.x,
            self.position.y,
            self.position.z,
            q.w,
            q.i,
            q.j,
            q.k,
            self.gripper.unwrap_or(1.0),
        ];
        for (i, v) in floats.iter().enumerate() {
            out[20 + 8 * i..28 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        out
    }
}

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
    /// Longest press, s.
    pub max_press_s: f64,
    /// Device stream rate, Hz.
    pub rate_hz: f64,
    /// Where the hand rests, device frame, m.
    pub rest: Vector3<f64>,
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
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Watching,
    Reacting {
        since_ns: u64,
    },
    Pressing {
        since_ns: u64,
        grasping: bool,
        bias: Vector3<f64>,
    },
    Letting {
        since_ns: u64,
    },
}

/// A scripted teacher for one task.
#[derive(Clone, Debug)]
pub struct Teacher {
    cfg: TeacherConfig,
    rng: StdRng,
    phase: Phase,
    hand: Vector3<f64>,
    sequence: u32,
    next_ns: u64,
    last_ns: u64,
    presses: u32,
}

/// The error the teacher sees: where the robot should be minus where it is heading (x, y),
/// and whether it concerns the grasp (true) or the placement.
pub fn near_miss(scene: &Scene) -> Option<(Vector3<f64>, f64, bool)> {
    let g = scene.geometry();
    let tcp = scene.tcp().position;
    let obj = scene.object();
    let [tx, ty] = TARGET_POSITION;
    if !scene.holding() {
        if scene.pad_width() < 0.6 * g.open_width {
            return None;
        }
        let c = object_centre(obj);
        let e = Vector3::new(c.x - tcp.x, c.y - tcp.y, 0.0);
        let low = tcp.z < obj.shape.bounding_radius() * 2.0 + 0.12;
        let close = e.norm() < 0.06;
        let clearance = (g.open_width - super::contact::width(&obj.shape)) / 2.0;
        let tol = if g.kind == TaskKind::CupUpright {
            clearance
        } else {
            clearance.min(0.012)
        };
        (low && close).then_some((e, 0.5 * tol, true))
    } else {
        let (at, tol) = match g.kind {
            TaskKind::PickPlace => (object_centre(obj), (g.box_inner - g.cube) / 2.0),
            TaskKind::Insertion => (object_centre(obj), g.bore_radius - g.part_radius),
            TaskKind::CupUpright => (obj.pose.position, g.spot_radius),
            TaskKind::Pouring => (pour_lip(obj, g.cup_radius).0, g.target_cup_radius - 0.01),
        };
        let e = Vector3::new(tx - at.x, ty - at.y, 0.0);
        (e.norm() < 0.08).then_some((e, 0.5 * tol, false))
    }
}

impl Teacher {
    /// A teacher; its imprecision and tremor draw from `seed`.
    pub fn new(cfg: TeacherConfig, seed: u64) -> Self {
        Self {
            rng: StdRng::seed_from_u64(seed),
            phase: Phase::Watching,
            hand: cfg.rest,
            sequence: 0,
            next_ns: 0,
            last_ns: 0,
            presses: 0,
            cfg,
        }
    }

    /// How many times it pressed the button.
    pub fn presses(&self) -> u32 {
        self.presses
    }

    /// Whether the button is held now.
    pub fn pressing(&self) -> bool {
        matches!(self.phase, Phase::Pressing { .. })
    }

    /// Watch the scene at `now_ns`; returns a device sample when one is due (at the stream rate).
    pub fn step(&mut self, now_ns: u64, scene: &Scene) -> Option<DeviceSample> {
        let dt = now_ns.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = now_ns;
        let seen = near_miss(scene);
        let s = |ns: u64| ns as f64 * 1e-9;
        self.phase = match self.phase {
            Phase::Watching => match seen {
                Some((e, tol, _)) if e.norm() > tol => Phase::Reacting { since_ns: now_ns },
                _ => Phase::Watching,
            },
            Phase::Reacting { since_ns } => match seen {
                Some((e, tol, grasping)) if e.norm() > tol => {
                    if s(now_ns - since_ns) >= self.cfg.reaction_s {
                        self.presses += 1;
                        let bias =
                            Vector3::new(self.noise(), self.noise(), 0.0) * self.cfg.precision;
                        Phase::Pressing {
                            since_ns: now_ns,
                            grasping,
                            bias,
                        }
                    } else {
                        Phase::Reacting { since_ns }
                    }
                }
                _ => Phase::Watching,
            },
            Phase::Pressing {
                since_ns,
                grasping,
                bias,
            } => {
                let over = s(now_ns - since_ns) > self.cfg.max_press_s;
                // Hold while the same critical moment lasts: until the grasp closes or the
                // object is released.
                let moment = matches!(seen, Some((_, _, g)) if g == grasping);
                if over || !moment {
                    Phase::Letting { since_ns: now_ns }
                } else {
                    if let Some((e, _, _)) = seen {
                        let mut v = (e + bias) * self.cfg.gain;
                        if v.norm() > self.cfg.max_hand_speed {
                            v *= self.cfg.max_hand_speed / v.norm();
                        }
                        self.hand += v * dt;
                    }
                    Phase::Pressing {
                        since_ns,
                        grasping,
                        bias,
                    }
                }
            }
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
            gripper: None,
        })
    }

    fn noise(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }
}
