//! What the teacher sees: the near-miss of a grasp or a placement, from the gripper, the object
//! and the target.

use crate::contact::{MAX_PAD_OFFSET, object_centre, pour_lip};
use crate::scene::Scene;
use crate::task::{TARGET_POSITION, TaskGeometry, TaskKind};
use nalgebra::Vector3;

/// What the teacher sees at one moment of a task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seen {
    /// Where the gripper (grasp) or the held object (placement) should be minus where it is,
    /// horizontally (z = 0), m.
    pub error: Vector3<f64>,
    /// Errors below this are no near-miss: half the task's tolerance, m.
    pub tolerance: f64,
    /// Whether it concerns the grasp (true) or the placement.
    pub grasping: bool,
    /// Grasp: the height the fingertips should reach minus where they are, m (negative: go
    /// down); 0 for a placement.
    pub height_error: f64,
    /// Grasp: the fingertips are deep enough around the object to close on it.
    pub deep_enough: bool,
    /// Grasp: how far the fingertips are above the object's top, m (negative: below it).
    pub above_top: f64,
    /// Grasp: the sideways error along the closing axis beyond which the fingers, down
    /// beside the object, would strike it, m.
    pub clearance: f64,
    /// Grasp: the gripper's closing axis in the table plane (unit, z = 0).
    pub closing_axis: Vector3<f64>,
}

impl Seen {
    /// Whether an error `e` (as the teacher sees it) is small enough to go on: before a grasp,
    /// under half the clearance along the closing axis and under half the pads' centring
    /// limit along them; before a release, under the tolerance.
    pub fn aligned(&self, e: &Vector3<f64>) -> bool {
        if !self.grasping {
            return e.norm() <= self.tolerance;
        }
        let along = e.dot(&self.closing_axis).abs();
        let across = (e - self.closing_axis * e.dot(&self.closing_axis)).norm();
        along <= 0.5 * self.clearance && across <= 0.5 * MAX_PAD_OFFSET
    }

    /// Whether, down beside the object, moving by `e` would strike it with a finger.
    pub fn strikes(&self, e: &Vector3<f64>) -> bool {
        self.grasping && e.dot(&self.closing_axis).abs() > self.clearance
    }
}

/// Height of the top of the task's object where it starts, m.
fn object_top(g: &TaskGeometry) -> f64 {
    match g.kind {
        TaskKind::PickPlace => g.cube,
        TaskKind::Pouring => g.cup_height,
        TaskKind::CupUpright => 2.0 * g.cup_radius,
        TaskKind::Insertion => g.part_height,
    }
}

/// A held object this close to its target (horizontally) is watched for a near-miss of the
/// placement, m.
pub const PLACE_RADIUS: f64 = 0.08;

/// An object this close to the target (horizontally) has been placed, m.
const PLACED_RADIUS: f64 = 0.10;

/// How deep a person aims the fingertips below the object's top, m.
const AIM_DEPTH: f64 = 0.032;
/// Fingertips this far below the object's top are deep enough to close, m.
const CLOSE_DEPTH: f64 = 0.020;

/// The near-miss the teacher sees, if any: before a grasp, the gripper low over the table
/// within `watch_radius` of the object with its fingers open; while holding, the object
/// within [`PLACE_RADIUS`] of the target.
pub fn near_miss(scene: &Scene, watch_radius: f64) -> Option<Seen> {
    let g = scene.geometry();
    let tcp = scene.tcp().position;
    let obj = scene.object();
    let [tx, ty] = TARGET_POSITION;
    if !scene.holding() {
        if scene.pad_width() < 0.6 * g.open_width {
            return None;
        }
        let c = object_centre(obj);
        if (c.xy() - nalgebra::Vector2::new(tx, ty)).norm() < PLACED_RADIUS {
            // The object is at its target already: placed, nothing to grasp.
            return None;
        }
        let e = Vector3::new(c.x - tcp.x, c.y - tcp.y, 0.0);
        let top = object_top(g);
        let low = tcp.z < top + 0.15;
        let close = e.norm() < watch_radius;
        let clearance = (g.open_width - crate::contact::width(&obj.shape)) / 2.0;
        let x = scene.tcp().rotation * Vector3::x();
        let closing_axis = Vector3::new(x.x, x.y, 0.0)
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let tol = if g.kind == TaskKind::CupUpright {
            clearance
        } else {
            clearance.min(0.012)
        };
        (low && close).then_some(Seen {
            error: e,
            tolerance: 0.5 * tol,
            grasping: true,
            height_error: (top - AIM_DEPTH) - tcp.z,
            deep_enough: tcp.z <= top - CLOSE_DEPTH,
            above_top: tcp.z - top,
            clearance,
            closing_axis,
        })
    } else {
        let (at, tol) = match g.kind {
            TaskKind::PickPlace => (object_centre(obj), (g.box_inner - g.cube) / 2.0),
            TaskKind::Insertion => (object_centre(obj), g.bore_radius - g.part_radius),
            TaskKind::CupUpright => (obj.pose.position, g.spot_radius),
            TaskKind::Pouring => (pour_lip(obj, g.cup_radius).0, g.target_cup_radius - 0.01),
        };
        let e = Vector3::new(tx - at.x, ty - at.y, 0.0);
        (e.norm() < PLACE_RADIUS).then_some(Seen {
            error: e,
            tolerance: 0.5 * tol,
            grasping: false,
            height_error: 0.0,
            deep_enough: false,
            above_top: 0.0,
            clearance: tol,
            closing_axis: Vector3::x(),
        })
    }
}
