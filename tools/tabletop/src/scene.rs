//! The scene core: one task's objects and fixtures, stepped with the TCP pose and gripper
//! opening (sans-IO; time is passed in).

use super::contact::{
    self, Body, GraspFailure, compose, fall, object_centre, penetrates, probe_pads, relative,
};
use super::gripper::GripperGeometry;
use super::judge::{Judgement, judge};
use super::shape::Shape;
use super::task::{Placement, TARGET_POSITION, TaskGeometry, TaskKind};
use nalgebra::{UnitQuaternion, Vector3};
use shm_types::pose::Pose;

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

/// The manipulated object of a task at a placement.
pub fn initial_object(g: &TaskGeometry, p: &Placement) -> Body {
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p.yaw);
    let at = |z: f64| Vector3::new(p.xy.x, p.xy.y, z);
    match g.kind {
        TaskKind::PickPlace => Body {
            shape: Shape::Box {
                half_x: g.cube / 2.0,
                half_y: g.cube / 2.0,
                height: g.cube,
            },
            pose: Pose::new(at(0.0), yaw),
        },
        TaskKind::Pouring => Body {
            shape: cup(g),
            pose: Pose::new(at(0.0), yaw),
        },
        TaskKind::CupUpright => {
            // Lying on its side, opening towards −y (turned by the yaw).
            let rot = yaw
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
            let axis = rot * Vector3::z();
            let centre = at(g.cup_radius);
            Body {
                shape: cup(g),
                pose: Pose::new(centre - axis * (g.cup_height / 2.0), rot),
            }
        }
        TaskKind::Insertion => Body {
            shape: Shape::Cylinder {
                radius: g.part_radius,
                height: g.part_height,
            },
            pose: Pose::new(at(0.0), yaw),
        },
    }
}

fn cup(g: &TaskGeometry) -> Shape {
    Shape::Tube {
        outer: g.cup_radius,
        inner: g.cup_radius - 0.004,
        height: g.cup_height,
        floor: 0.006,
    }
}

/// The fixtures of a task (immovable): the box, the target cup or the housing.
pub fn fixtures(g: &TaskGeometry) -> Vec<Body> {
    let t = Vector3::new(TARGET_POSITION[0], TARGET_POSITION[1], 0.0);
    let at =
        |dx: f64, dy: f64| Pose::new(t + Vector3::new(dx, dy, 0.0), UnitQuaternion::identity());
    match g.kind {
        TaskKind::PickPlace => {
            let (i, w, h) = (g.box_inner / 2.0, g.box_wall, g.box_wall_height);
            let side = Shape::Box {
                half_x: w / 2.0,
                half_y: i + w,
                height: h,
            };
            let end = Shape::Box {
                half_x: i,
                half_y: w / 2.0,
                height: h,
            };
            vec![
                Body {
                    shape: Shape::Box {
                        half_x: i,
                        half_y: i,
                        height: 0.005,
                    },
                    pose: at(0.0, 0.0),
                },
                Body {
                    shape: side,
                    pose: at(-(i + w / 2.0), 0.0),
                },
                Body {
                    shape: side,
                    pose: at(i + w / 2.0, 0.0),
                },
                Body {
                    shape: end,
                    pose: at(0.0, -(i + w / 2.0)),
                },
                Body {
                    shape: end,
                    pose: at(0.0, i + w / 2.0),
                },
            ]
        }
        TaskKind::Pouring => vec![Body {
            shape: Shape::Tube {
                outer: g.target_cup_radius,
                inner: g.target_cup_radius - 0.004,
                height: g.target_cup_height,
                floor: 0.006,
            },
            pose: at(0.0, 0.0),
        }],
        TaskKind::CupUpright => Vec::new(),
        TaskKind::Insertion => vec![Body {
            shape: Shape::Tube {
                outer: g.housing_radius,
                inner: g.bore_radius,
                height: g.housing_height,
                floor: g.housing_floor,
            },
            pose: at(0.0, 0.0),
        }],
    }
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

    fn try_grasp(&mut self, ev: &mut StepEvents) {
        let c = probe_pads(&self.gripper, &self.tcp, &self.object);
        let Some(w) = c.width() else { return };
        if self.width > w + 0.0005 {
            return; // pads have not reached the object yet
        }
        match contact::judge_grasp(&self.tcp, &self.object, &c) {
            Ok(()) => {
                self.object.pose = contact::centre_in_grasp(&self.tcp, &self.object, &c);
                let rel = relative(&self.tcp, &self.object.pose);
                self.held = Some(Held {
                    rel,
                    width: w,
                    slip: 0.0,
                });
                self.width = w;
                self.events.grasps += 1;
                ev.grasped = true;
            }
            Err(f) => {
                // A failed grasp squeezes the object out sideways along the pads.
                let y = self.tcp.rotation * Vector3::y();
                let mut dir = Vector3::new(y.x, y.y, 0.0) * c.centre_tcp.y.signum();
                if dir.norm() < 1e-9 {
                    dir = Vector3::x();
                }
                let dir = dir.normalize();
                for (k, (shape, pose)) in self
                    .gripper
                    .solids(&self.tcp, self.width)
                    .into_iter()
                    .enumerate()
                {
                    let samples = if k == 2 {
                        &self.palm_samples
                    } else {
                        &self.finger_samples
                    };
                    let solid = Body { shape, pose };
                    contact::push_out(
                        &mut self.object,
                        &self.object_samples,
                        &solid,
                        samples,
                        &dir,
                    );
                }
                self.events.failed_grasps += 1;
                self.events.last_grasp_failure = Some(f);
                ev.grasp_failed = Some(f);
            }
        }
    }

    fn push_by_gripper(&mut self, prev_tcp: &Pose, prev_width: f64, dt: f64, ev: &mut StepEvents) {
        let reach = self.object.shape.bounding_radius() + self.gripper.finger_length + 0.1;
        if (object_centre(&self.object) - self.tcp.position).norm() > reach {
            self.touching = false;
            return;
        }
        let now = self.gripper.solids(&self.tcp, self.width);
        let before = self.gripper.solids(prev_tcp, prev_width);
        let mut touching = false;
        for (k, (shape, pose)) in now.into_iter().enumerate() {
            let samples = if k == 2 {
                &self.palm_samples
            } else {
                &self.finger_samples
            };
            let solid = Body { shape, pose };
            if !penetrates(&self.object, &self.object_samples, &solid, samples) {
                continue;
            }
            let moved = pose.position - before[k].1.position;
            let mut dir = Vector3::new(moved.x, moved.y, 0.0);
            let from_above = dir.norm() < 1e-4;
            if from_above {
                let c = object_centre(&self.object) - pose.position;
                dir = Vector3::new(c.x, c.y, 0.0);
            }
            if dir.norm() < 1e-9 {
                dir = Vector3::x();
            }
            let dir = dir.normalize();
            let o = &self.object;
            let upright = contact::axis(o).z > 0.9;
            let tall = o.shape.height() > contact::TIP_RATIO * contact::width(&o.shape);
            let contact_height = self.tcp.position.z.max(0.0) - o.pose.position.z;
            let hand = self.tcp.position - prev_tcp.position;
            let hand_moving = hand.x.hypot(hand.y) > contact::TIP_SPEED * dt;
            if upright
                && tall
                && (hand_moving || from_above)
                && contact_height > o.shape.height() / 2.0
            {
                contact::tip_over(&mut self.object, &dir);
                self.events.tipped = true;
            } else if from_above && !self.touching {
                // Coming down on it: the object squirts out from under the solid and twists.
                let lever = (object_centre(&self.object) - pose.position).cross(&dir).z;
                contact::twist(
                    &mut self.object,
                    contact::KNOCK_TWIST * if lever < 0.0 { -1.0 } else { 1.0 },
                );
            }
            touching = true;
            contact::push_out(
                &mut self.object,
                &self.object_samples,
                &solid,
                samples,
                &dir,
            );
            self.events.knock_steps += 1;
            ev.knocked = true;
        }
        self.touching = touching;
    }

    fn touch_fixtures_and_table(&mut self) {
        if self.tcp.position.z < 0.0 {
            self.events.table_steps += 1;
        }
        let solids = self.gripper.solids(&self.tcp, self.width);
        let tcp = self.tcp.position;
        let hit = self.fixed.iter().any(|(f, fs)| {
            let reach = f.shape.bounding_radius() + self.gripper.finger_length + 0.1;
            if (object_centre(f) - tcp).norm() > reach {
                return false;
            }
            solids.iter().enumerate().any(|(k, (shape, pose))| {
                let samples = if k == 2 {
                    &self.palm_samples
                } else {
                    &self.finger_samples
                };
                penetrates(
                    &Body {
                        shape: *shape,
                        pose: *pose,
                    },
                    samples,
                    f,
                    fs,
                )
            })
        });
        if hit {
            self.events.fixture_steps += 1;
        }
    }
}
