//! Success by geometry, judged on the scene's state (see the rules in [`crate`]).

use super::contact::{Body, axis, object_centre};
use super::scene::{POUR_TIME_NS, SceneEvents};
use super::task::{TARGET_POSITION, TaskGeometry, TaskKind};

/// Depth the round part must reach below the housing's top, m.
pub const INSERTION_DEPTH: f64 = 0.025;
/// Largest tilt of a cup standing upright, rad (10°).
pub const UPRIGHT_TILT: f64 = 0.1745;
/// Largest tilt of an inserted part, rad (5°).
pub const INSERTED_TILT: f64 = 0.0873;

/// The verdict and the rule that decided it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Judgement {
    /// Whether the task's success rule holds.
    pub success: bool,
    /// Which part of the rule decided, in words.
    pub reason: &'static str,
}

fn verdict(success: bool, reason: &'static str) -> Judgement {
    Judgement { success, reason }
}

/// Judge a task by geometry.
pub fn judge(g: &TaskGeometry, object: &Body, holding: bool, ev: &SceneEvents) -> Judgement {
    let [tx, ty] = TARGET_POSITION;
    let c = object_centre(object);
    let (dx, dy) = (c.x - tx, c.y - ty);
    let tilt = axis(object).z.clamp(-1.0, 1.0).acos();
    match g.kind {
        TaskKind::PickPlace => {
            if holding {
                return verdict(false, "cube still held");
            }
            let inside = dx.abs() < g.box_inner / 2.0 && dy.abs() < g.box_inner / 2.0;
            let on_floor = (c.z - (0.005 + g.cube / 2.0)).abs() < 0.003;
            match (inside, on_floor) {
                (true, true) => verdict(true, "cube rests on the box floor"),
                (true, false) => verdict(false, "cube above the box but not on its floor"),
                _ => verdict(false, "cube not in the box"),
            }
        }
        TaskKind::Pouring => {
            if ev.poured_ns >= POUR_TIME_NS {
                verdict(true, "poured over the target cup")
            } else if ev.tipped {
                verdict(false, "cup knocked over")
            } else {
                verdict(false, "lip never over the target cup long enough")
            }
        }
        TaskKind::CupUpright => {
            if holding {
                return verdict(false, "cup still held");
            }
            let base = object.pose.position;
            let on_spot = (base.x - tx).hypot(base.y - ty) <= g.spot_radius;
            if tilt > UPRIGHT_TILT {
                verdict(false, "cup not upright")
            } else if base.z > 0.003 {
                verdict(false, "cup not standing on the table")
            } else if !on_spot {
                verdict(false, "cup upright but off the spot")
            } else {
                verdict(true, "cup upright on the spot")
            }
        }
        TaskKind::Insertion => {
            let centred = dx.hypot(dy) <= g.bore_radius - g.part_radius + 0.0005;
            let deep = object.pose.position.z <= g.housing_height - INSERTION_DEPTH;
            if tilt > INSERTED_TILT {
                verdict(false, "part tilted")
            } else if !centred {
                verdict(false, "part not in the bore")
            } else if !deep {
                verdict(false, "part not inserted to depth")
            } else {
                verdict(true, "part inserted to depth")
            }
        }
    }
}
