//! Scripted experts, one per task, standing in for a person teleoperating the robot: each plans
//! a keyframe trajectory from the true object pose, with a person's variety drawn per run
//! (overall speed, approach height and path, pauses, small aiming errors well inside the
//! tolerances).

use super::contact::{Body, compose, pour_lip, relative};
use super::scene::initial_object;
use super::task::{Placement, TARGET_POSITION, TaskGeometry, TaskKind};
use super::trajectory::{MotionLimits, Trajectory};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use shm_types::pose::Pose;
use std::f64::consts::{FRAC_PI_2, PI};

/// Where every episode starts: above the workspace, gripper pointing down, open.
pub fn home_pose() -> Pose {
    Pose::new(Vector3::new(0.0, -0.62, 0.32), top_down(0.0))
}

/// Gripper pointing straight down (tool z = −world z), closing axis turned by `yaw` from world x.
pub fn top_down(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
}

/// The variety of one demonstration, drawn per run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Overall speed factor (1 = nominal).
    pub speed: f64,
    /// Height of the pre-grasp hover above the grasp, m.
    pub approach: f64,
    /// Height of the transport above the table, m.
    pub transport: f64,
    /// Sideways swing of the transport path at its middle (x, y), m.
    pub swing: [f64; 2],
    /// Pause before closing, s.
    pub pause: f64,
    /// Aiming error of the grasp point (along the closing axis, along the pads), m.
    pub grasp_error: [f64; 2],
    /// Aiming error of the placement (x, y), m.
    pub place_error: [f64; 2],
    /// How deep the fingertips go below the object's top, m.
    pub depth: f64,
    /// Rotation of the wrist about the vertical at the grasp (round objects only), rad.
    pub wrist_yaw: f64,
    /// Whether the moves keep within the robot's limits.
    pub pace: Pace,
}

/// How the expert's moves are timed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pace {
    /// Each move takes the time its style gives it, whatever speed that asks for (up to about
    /// 0.47 m/s and 2.3 rad/s at the nominal style, above the control loop's envelope): how the
    /// bundled policies' demonstrations were made.
    #[default]
    Free,
    /// Every move within [`MotionLimits::ROBOT`], and a wait of [`START_HOLD_S`] at the start:
    /// a plan the control loop executes within 1.4 mm (through rt-loop's core, every task).
    Robot,
}

impl Pace {
    /// Every pace, for parsing and tests.
    pub const ALL: [Pace; 2] = [Pace::Free, Pace::Robot];

    /// The name used on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Pace::Free => "free",
            Pace::Robot => "robot",
        }
    }

    /// Parse a name from [`Pace::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }
}

/// How much a demonstrator varies from one demonstration to the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variety {
    /// A person's variety: speed, approach and transport heights, swing, pause, grasp depth and
    /// (round objects) wrist yaw drawn per demonstration ([`Style::draw`]).
    Person,
    /// One way of doing the task, as a practised operator repeats it: the nominal style with
    /// only the small aiming errors drawn ([`Style::steady`]).
    Steady,
}

impl Variety {
    /// Every variety, for parsing and tests.
    pub const ALL: [Variety; 2] = [Variety::Person, Variety::Steady];

    /// The name used on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Variety::Person => "person",
            Variety::Steady => "steady",
        }
    }

    /// Parse a name from [`Variety::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }
}

/// Half-width of the aiming error drawn for `kind`, m (tighter for insertion's bore).
fn aim(kind: TaskKind) -> f64 {
    if kind == TaskKind::Insertion {
        0.0008
    } else {
        0.0015
    }
}

impl Style {
    /// A style drawn with the given variety.
    pub fn draw_with(kind: TaskKind, variety: Variety, rng: &mut impl Rng) -> Self {
        match variety {
            Variety::Person => Self::draw(kind, rng),
            Variety::Steady => Self::steady(kind, rng),
        }
    }

    /// The nominal style with aiming errors drawn as [`Style::draw`] draws them (within
    /// ±`aim` across the pads, ±2·`aim` along them, ±`aim` at the placement).
    pub fn steady(kind: TaskKind, rng: &mut impl Rng) -> Self {
        let a = aim(kind);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
        Self {
            grasp_error: [u(-a, a), u(-2.0 * a, 2.0 * a)],
            place_error: [u(-a, a), u(-a, a)],
            ..Self::nominal()
        }
    }

    /// A person's variety for `kind`; aiming errors are kept well inside the task's tolerance.
    pub fn draw(kind: TaskKind, rng: &mut impl Rng) -> Self {
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
        let aim = aim(kind);
        Self {
            speed: u(0.75, 1.3),
            approach: u(0.07, 0.13),
            transport: u(0.17, 0.23),
            swing: [u(-0.03, 0.03), u(-0.03, 0.03)],
            pause: u(0.1, 0.5),
            grasp_error: [u(-aim, aim), u(-2.0 * aim, 2.0 * aim)],
            place_error: [u(-aim, aim), u(-aim, aim)],
            depth: u(0.030, 0.038),
            wrist_yaw: if kind == TaskKind::PickPlace {
                0.0
            } else {
                u(-0.15, 0.15)
            },
            pace: Pace::Free,
        }
    }

    /// The nominal style (no variety), for tests.
    pub fn nominal() -> Self {
        Self {
            speed: 1.0,
            approach: 0.10,
            transport: 0.20,
            swing: [0.0, 0.0],
            pause: 0.3,
            grasp_error: [0.0, 0.0],
            place_error: [0.0, 0.0],
            depth: 0.034,
            wrist_yaw: 0.0,
            pace: Pace::Free,
        }
    }
}

/// Duration of a move of `dist` m at the style's speed (at least `min` s).
fn move_time(s: &Style, dist: f64, v: f64, min: f64) -> f64 {
    (dist / (v * s.speed)).max(min / s.speed)
}

/// How long the expert at [`Pace::Robot`] waits at its start pose before moving, s: longer than
/// the control loop takes to receive its first chunk (the default schedule asks for it 0.25 s
/// ahead), so the first chunk asks the robot to start from rest where it is, not from a point
/// the plan has already moved past.
pub const START_HOLD_S: f64 = 0.3;

/// Plan the expert's trajectory for the task with the object at `placement`, starting at `start`.
pub fn plan(g: &TaskGeometry, placement: &Placement, start: &Pose, s: &Style) -> Trajectory {
    let mut tr = match s.pace {
        Pace::Free => Trajectory::start(*start, 1.0),
        Pace::Robot => {
            let mut tr = Trajectory::start_within(*start, 1.0, MotionLimits::ROBOT);
            tr.hold(1.0, START_HOLD_S);
            tr
        }
    };
    let held = grasp_and_lift(&mut tr, g, placement, start, s);
    match g.kind {
        TaskKind::PickPlace | TaskKind::Insertion => place_down(&mut tr, g, s, &held),
        TaskKind::Pouring => pour(&mut tr, g, s, &held),
        TaskKind::CupUpright => set_upright(&mut tr, s, &held),
    }
    tr
}

/// The expert's hold on the object once it is grasped and lifted.
struct Held {
    /// The object where it starts.
    object: Body,
    /// The tool's top-down rotation at the grasp.
    rot: UnitQuaternion<f64>,
    /// Height of the grasped object's top above the table, m.
    top: f64,
    /// The object relative to the tool in the grasp the expert expects (centred in the pads).
    rel: Pose,
    /// The tool after the lift.
    lift: Pose,
    /// Where the object goes: the target (x, y) with the placement's aiming error, z = 0.
    target_xy: Vector3<f64>,
}

/// The pose `h` m above `p`.
fn above(p: &Pose, h: f64) -> Pose {
    Pose::new(p.position + Vector3::new(0.0, 0.0, h), p.rotation)
}

/// Approach, grasp (with the style's aiming error and pause) and lift to the transport height.
fn grasp_and_lift(
    tr: &mut Trajectory,
    g: &TaskGeometry,
    placement: &Placement,
    start: &Pose,
    s: &Style,
) -> Held {
    let object = initial_object(g, placement);
    // Grasp point: on the object's axis for upright objects, at its middle for the lying cup.
    let (grasp_xy, top, yaw) = match g.kind {
        TaskKind::PickPlace => (placement.xy, g.cube, placement.yaw),
        TaskKind::Pouring => (placement.xy, g.cup_height, s.wrist_yaw),
        TaskKind::CupUpright => (placement.xy, 2.0 * g.cup_radius, placement.yaw),
        TaskKind::Insertion => (placement.xy, g.part_height, s.wrist_yaw),
    };
    let rot = top_down(yaw);
    let err = rot * Vector3::new(s.grasp_error[0], -s.grasp_error[1], 0.0);
    let grasp = Pose::new(
        Vector3::new(grasp_xy.x, grasp_xy.y, top - s.depth) + err,
        rot,
    );
    let pre = above(&grasp, s.approach);
    tr.to(
        pre,
        1.0,
        move_time(s, (pre.position - start.position).norm(), 0.25, 0.8),
    );
    tr.to(grasp, 1.0, move_time(s, s.approach, 0.10, 0.5));
    tr.hold(1.0, s.pause / s.speed);
    tr.hold(0.0, 0.6);
    // The grasp the expert expects: the object centred in the pads.
    let nominal_grasp = Pose::new(Vector3::new(grasp_xy.x, grasp_xy.y, top - s.depth), rot);
    let rel = relative(&nominal_grasp, &object.pose);
    let lift = Pose::new(
        Vector3::new(grasp.position.x, grasp.position.y, s.transport),
        grasp.rotation,
    );
    tr.to(
        lift,
        0.0,
        move_time(s, s.transport - grasp.position.z, 0.15, 0.6),
    );
    let [tx, ty] = TARGET_POSITION;
    let target_xy = Vector3::new(tx + s.place_error[0], ty + s.place_error[1], 0.0);
    Held {
        object,
        rot,
        top,
        rel,
        lift,
        target_xy,
    }
}

/// Pick-place and insertion: over the target, down, release, and up again. The cube is
/// released with its base 15 mm above the box floor; the part with the fingertips just above
/// the housing (the part already in the bore).
fn place_down(tr: &mut Trajectory, g: &TaskGeometry, s: &Style, h: &Held) {
    let insertion = g.kind == TaskKind::Insertion;
    let tcp_above_base = h.top - s.depth;
    let z = if insertion {
        g.housing_height + 0.004
    } else {
        0.005 + 0.015 + tcp_above_base
    };
    let place = Pose::new(h.target_xy + Vector3::new(0.0, 0.0, z), h.rot);
    let over = Pose::new(
        Vector3::new(place.position.x, place.position.y, s.transport),
        h.rot,
    );
    transfer(tr, s, &h.lift, &over);
    let hover = above(&place, if insertion { 0.05 } else { 0.03 });
    tr.to(
        hover,
        0.0,
        move_time(s, over.position.z - hover.position.z, 0.12, 0.5),
    );
    let v = if insertion { 0.03 } else { 0.08 };
    tr.to(
        place,
        0.0,
        move_time(s, hover.position.z - place.position.z, v, 0.4),
    );
    tr.hold(0.0, 0.2 / s.speed);
    tr.hold(1.0, 0.5);
    let up = above(&place, 0.12);
    tr.to(up, 1.0, move_time(s, 0.12, 0.15, 0.6));
}

/// Pouring: tilt about world y so the lip leads towards +x, lip above the target cup's rim;
/// hold, and tilt back.
fn pour(tr: &mut Trajectory, g: &TaskGeometry, s: &Style, h: &Held) {
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.85);
    let poured_rot = tilt * h.rot;
    let lip_goal = h.target_xy + Vector3::new(-0.008, 0.0, g.target_cup_height + 0.035);
    let at_origin = Body {
        shape: h.object.shape,
        pose: compose(&Pose::new(Vector3::zeros(), poured_rot), &h.rel),
    };
    let (lip, _) = pour_lip(&at_origin, g.cup_radius);
    let pour = Pose::new(lip_goal - lip, poured_rot);
    let over = Pose::new(
        Vector3::new(
            pour.position.x - 0.05,
            pour.position.y,
            s.transport.max(pour.position.z + 0.06),
        ),
        h.rot,
    );
    transfer(tr, s, &h.lift, &over);
    // Slow enough that the UR10 wrist stays under its joint speed limit near the wrist
    // singularity the tilt passes.
    tr.to(pour, 0.0, 2.6 / s.speed);
    tr.hold(0.0, 1.0 + 0.4 * s.pause);
    tr.to(over, 0.0, 2.6 / s.speed);
}

/// Cup upright: turn the cup about world x by −90° (its axis from −y to up, the tool to −y),
/// set it down, release, back off along the tool axis (out of the pads), then up.
fn set_upright(tr: &mut Trajectory, s: &Style, h: &Held) {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2);
    let turned = turn * h.rot;
    let cup_goal = Pose::new(
        h.target_xy + Vector3::new(0.0, 0.0, 0.004),
        turn * h.object.pose.rotation,
    );
    let place = compose(&cup_goal, &relative(&h.rel, &Pose::identity()));
    let up_turned = Pose::new(place.position + Vector3::new(0.0, 0.0, 0.06), turned);
    let over = Pose::new(
        Vector3::new(up_turned.position.x, up_turned.position.y, s.transport),
        h.rot,
    );
    transfer(tr, s, &h.lift, &over);
    tr.to(up_turned, 0.0, 1.3 / s.speed);
    tr.to(place, 0.0, move_time(s, 0.06, 0.06, 0.6));
    tr.hold(0.0, 0.2 / s.speed);
    tr.hold(1.0, 0.5);
    let back = Pose::new(place.position + Vector3::new(0.0, 0.08, 0.0), turned);
    tr.to(back, 1.0, move_time(s, 0.08, 0.12, 0.6));
    tr.to(above(&back, 0.1), 1.0, move_time(s, 0.1, 0.15, 0.5));
}

/// Transport from `a` to `b` through a swung midpoint.
fn transfer(tr: &mut Trajectory, s: &Style, a: &Pose, b: &Pose) {
    let mid = (a.position + b.position) / 2.0 + Vector3::new(s.swing[0], s.swing[1], 0.02);
    let d = (b.position - a.position).norm();
    let rot = a.rotation.slerp(&b.rotation, 0.5);
    tr.to(Pose::new(mid, rot), 0.0, move_time(s, d / 2.0, 0.25, 0.5));
    tr.to(*b, 0.0, move_time(s, d / 2.0, 0.25, 0.5));
}
