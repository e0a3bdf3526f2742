//! The scene core: one task's objects and fixtures, stepped with the TCP pose and gripper
//! opening (sans-IO; time is passed in).

use super::contact::{self, Body, GraspFailure, compose, fall, penetrates, relative};
use super::gripper::GripperGeometry;
use super::judge::{Judgement, judge};
use super::shape::Shape;
use super::task::{Placement, TaskGeometry, TaskKind};
use nalgebra::{UnitQuaternion, Vector3};
use shm_types::pose::Pose;

mod layout;
mod touch;

pub use layout::{fixtures, initial_object};

/// How far a held object may slide in the pads when pressed against something before it is
/// stripped from the grasp, m.
pub const MAX_GRASP_SLIP: f64 = 0.02;
/// Smallest lip tilt that pours, rad (70°).
pub const POUR_TILT: f64 = 1.22;
/// How long the lip must stay over the target cup while tilted for the pour to count, ns.
pub const POUR_TIME_NS: u64 = 500_000_000;

/// Counters and flags of what happened so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SceneEvents {
    /// Control steps in which the gripper pushed the free object.
    pub knock_steps: u32,
    /// Whether the object was ever tipped over by a push.
    pub tipped: bool,
    /// Successful grasps.
    pub grasps: u32,
    /// The last failed grasp, if any.
    pub last_grasp_failure: Option<GraspFailure>,
    /// Failed grasps.
    pub failed_grasps: u32,
    /// Times the held object was stripped from the grasp by a collision.
    pub strips: u32,
    /// Releases (the gripper opened on a held object).
    pub releases: u32,
    /// Control steps in which the gripper touched a fixture.
    pub fixture_steps: u32,
    /// Control steps in which the fingertips were below the table top.
    pub table_steps: u32,
    /// Time the lip was over the target cup while tilted past [`POUR_TILT`], ns.
    pub poured_ns: u64,
}

/// What changed in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepEvents {
    /// The object became held.
    pub grasped: bool,
    /// A grasp was tried and failed.
    pub grasp_failed: Option<GraspFailure>,
    /// The object was released and fell to rest.
    pub released: bool,
    /// The gripper pushed the object.
    pub knocked: bool,
    /// A collision stripped the held object.
    pub stripped: bool,
}

/// The grasp on a held object.
#[derive(Clone, Copy, Debug)]
struct Held {
    rel: Pose,
    width: f64,
    slip: f64,
}

/// The tabletop of one task.
#[derive(Clone, Debug)]
pub struct Scene {
    geometry: TaskGeometry,
    gripper: GripperGeometry,
    object: Body,
    object_samples: Vec<Vector3<f64>>,
    fixed: Vec<(Body, Vec<Vector3<f64>>)>,
    finger_samples: Vec<Vector3<f64>>,
    palm_samples: Vec<Vector3<f64>>,
    held: Option<Held>,
    /// Pad width the fingers cannot close past (an object still between them).
    blocked_width: f64,
    /// Whether the gripper touched the free object in the last step.
    touching: bool,
    tcp: Pose,
    width: f64,
    last_ns: Option<u64>,
    events: SceneEvents,
}

impl Scene {
    /// A scene of the task with the object at `placement`, the gripper open far above.
    pub fn new(geometry: TaskGeometry, placement: Placement) -> Self {
        let gripper = GripperGeometry::with_open_width(geometry.open_width);
        let object = initial_object(&geometry, &placement);
        let fixed = fixtures(&geometry)
            .into_iter()
            .map(|b| (b, b.shape.surface_samples()))
            .collect();
        Self {
            object_samples: object.shape.surface_samples(),
            finger_samples: gripper.finger_shape().surface_samples(),
            palm_samples: gripper.palm_shape().surface_samples(),
            geometry,
            gripper,
            object,
            fixed,
            held: None,
            blocked_width: 0.0,
            touching: false,
            tcp: Pose::new(Vector3::new(0.0, -0.7, 0.5), UnitQuaternion::identity()),
            width: geometry.open_width,
            last_ns: None,
            events: SceneEvents::default(),
        }
    }

    /// The task's geometry.
    pub fn geometry(&self) -> &TaskGeometry {
        &self.geometry
    }

    /// The gripper's geometry.
    pub fn gripper(&self) -> &GripperGeometry {
        &self.gripper
    }

    /// The manipulated object (its true pose).
    pub fn object(&self) -> &Body {
        &self.object
    }

    /// The fixtures.
    pub fn fixtures(&self) -> impl Iterator<Item = &Body> {
        self.fixed.iter().map(|(b, _)| b)
    }

    /// Whether the gripper holds the object.
    pub fn holding(&self) -> bool {
        self.held.is_some()
    }

    /// Pad width now, m.
    pub fn pad_width(&self) -> f64 {
        self.width
    }

    /// TCP pose of the last step.
    pub fn tcp(&self) -> &Pose {
        &self.tcp
    }

    /// What happened so far.
    pub fn events(&self) -> &SceneEvents {
        &self.events
    }

    /// The gripper's solids now (fingers and palm), for the camera.
    pub fn gripper_solids(&self) -> [(Shape, Pose); 3] {
        self.gripper.solids(&self.tcp, self.width)
    }

    /// Success or failure by the task's geometric rule, now.
    pub fn judge(&self) -> Judgement {
        judge(&self.geometry, &self.object, self.holding(), &self.events)
    }

    /// Advance to `now_ns` with the measured TCP pose and gripper opening (0 closed … 1 open).
    /// Non-finite input is ignored (the scene keeps its last state).
    pub fn step(&mut self, tcp: &Pose, gripper: f64, now_ns: u64) -> StepEvents {
        let mut ev = StepEvents::default();
        if !tcp.is_finite() || !gripper.is_finite() {
            return ev;
        }
        let dt_ns = self.last_ns.map_or(0, |t| now_ns.saturating_sub(t));
        self.last_ns = Some(now_ns);
        let prev_tcp = self.tcp;
        let prev_width = self.width;
        let commanded = gripper.clamp(0.0, 1.0) * self.gripper.open_width;
        if commanded > self.blocked_width + 0.002 {
            self.blocked_width = 0.0;
        }
        let floor = self.held.map_or(self.blocked_width, |h| h.width);
        self.tcp = *tcp;
        self.width = commanded.max(floor);

        if let Some(h) = self.held {
            if commanded > h.width + 0.002 {
                self.release(&mut ev, false);
            } else {
                self.carry(h, &mut ev, dt_ns);
            }
        } else {
            if self.width < prev_width - 1e-9 {
                self.try_grasp(&mut ev);
            }
            if self.held.is_none() {
                self.push_by_gripper(&prev_tcp, prev_width, dt_ns as f64 * 1e-9, &mut ev);
            }
        }
        self.touch_fixtures_and_table();
        ev
    }

    fn release(&mut self, ev: &mut StepEvents, stripped: bool) {
        let width = self.held.map_or(0.0, |h| h.width);
        self.held = None;
        fall(&mut self.object, &self.object_samples, &self.fixed);
        if stripped {
            self.events.strips += 1;
            ev.stripped = true;
            self.blocked_width = width;
        } else {
            self.events.releases += 1;
            ev.released = true;
        }
    }

    fn carry(&mut self, mut h: Held, ev: &mut StepEvents, dt_ns: u64) {
        self.object.pose = compose(&self.tcp, &h.rel);
        // Slip rule: pressed against a fixture or the table, the object slides up in the pads
        // (1 mm steps) up to MAX_GRASP_SLIP; beyond that it is stripped.
        while self.held_collides() {
            if h.slip >= MAX_GRASP_SLIP {
                self.held = Some(h);
                self.release(ev, true);
                return;
            }
            self.object.pose.position.z += 0.001;
            h.slip += 0.001;
            h.rel = relative(&self.tcp, &self.object.pose);
        }
        self.held = Some(h);
        if self.geometry.kind == TaskKind::Pouring {
            self.pour_check(dt_ns);
        }
    }

    fn held_collides(&self) -> bool {
        contact::below_table(&self.object, &self.object_samples)
            || self
                .fixed
                .iter()
                .any(|(f, fs)| penetrates(&self.object, &self.object_samples, f, fs))
    }

    fn pour_check(&mut self, dt_ns: u64) {
        let (lip, tilt) = contact::pour_lip(&self.object, self.geometry.cup_radius);
        let Some((target, _)) = self.fixed.first() else {
            return;
        };
        let top = self.geometry.target_cup_height;
        let dx = lip.x - target.pose.position.x;
        let dy = lip.y - target.pose.position.y;
        let inner = self.geometry.target_cup_radius - 0.004;
        let over = dx.hypot(dy) < inner - 0.005 && lip.z > top && lip.z < top + 0.12;
        if tilt > POUR_TILT && over {
            self.events.poured_ns += dt_ns;
        }
    }
}
