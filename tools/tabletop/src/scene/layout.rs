//! Where a task's bodies start: the manipulated object at its placement and the fixtures.

use super::super::contact::Body;
use super::super::shape::Shape;
use super::super::task::{Placement, TARGET_POSITION, TaskGeometry, TaskKind};
use nalgebra::{UnitQuaternion, Vector3};
use shm_types::pose::Pose;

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
