//! Kinematic contact rules: grasp, knock, strip and fall. Each rule is a plain function of the
//! geometry; the module documentation of [`crate`] states them in words.

use super::gripper::GripperGeometry;
use super::shape::{Shape, to_local, to_world};
use nalgebra::{UnitQuaternion, Vector3};
use shm_types::pose::Pose;

/// A solid placed in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Its shape.
    pub shape: Shape,
    /// Its pose (base centre, axis = local z).
    pub pose: Pose,
}

/// Minimum length of pad contact along the tool axis for a grasp to hold, m.
pub const MIN_CONTACT_DEPTH: f64 = 0.012;
/// Largest offset of the object's centre from the pad centre along the pads for a grasp to
/// hold, m (beyond it the object twists out of the pads).
pub const MAX_PAD_OFFSET: f64 = 0.012;
/// Largest misalignment between the pads and a box face (or a round body's axis), rad.
pub const MAX_FACE_MISALIGNMENT: f64 = 0.17;
/// Twist about the vertical given to an object a solid comes down on, rad.
pub const KNOCK_TWIST: f64 = 0.44;
/// A standing object taller than this ratio of height to width tips when the moving hand
/// pushes it above half its height.
pub const TIP_RATIO: f64 = 1.2;
/// Horizontal TCP speed above which a push is a knock that can tip, m/s (slower pushes, such
/// as the pads closing on a still hand, slide the object).
pub const TIP_SPEED: f64 = 0.02;

/// Whether any surface sample of `a` lies inside `b`, or any of `b` inside `a`.
pub fn penetrates(
    a: &Body,
    a_samples: &[Vector3<f64>],
    b: &Body,
    b_samples: &[Vector3<f64>],
) -> bool {
    // Broad phase: bounding spheres apart, no contact.
    let gap = (object_centre(a) - object_centre(b)).norm();
    if gap > a.shape.bounding_radius() + b.shape.bounding_radius() {
        return false;
    }
    a_samples
        .iter()
        .any(|s| b.shape.contains(&b.pose, &to_world(&a.pose, s)))
        || b_samples
            .iter()
            .any(|s| a.shape.contains(&a.pose, &to_world(&b.pose, s)))
}

/// Whether any sample of `a` lies below the table top by more than 1 mm.
pub fn below_table(a: &Body, a_samples: &[Vector3<f64>]) -> bool {
    a_samples.iter().any(|s| to_world(&a.pose, s).z < -0.001)
}

/// What the pads found when the gripper closed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PadContact {
    /// Contact on the −x pad, TCP x of the object's surface.
    pub left: Option<f64>,
    /// Contact on the +x pad.
    pub right: Option<f64>,
    /// Length of the contact along the tool axis, m.
    pub depth: f64,
    /// Object centre in the TCP frame.
    pub centre_tcp: Vector3<f64>,
}

impl PadContact {
    /// Width of the object between the pads, when both touch.
    pub fn width(&self) -> Option<f64> {
        Some(self.right? - self.left?)
    }
}

/// Probe the object between the pads: rays from each open pad towards the other, over a grid
/// on the pad face (3 rows along y, levels every 3 mm along the tool axis).
pub fn probe_pads(g: &GripperGeometry, tcp: &Pose, object: &Body) -> PadContact {
    let half = g.open_width / 2.0;
    let (mut left, mut right): (Option<f64>, Option<f64>) = (None, None);
    let (mut z_lo, mut z_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let levels = (g.finger_length / 0.003) as usize;
    for row in [-0.5, 0.0, 0.5] {
        let y = row * g.pad_width;
        for lv in 0..levels {
            let z = -0.0015 - 0.003 * lv as f64;
            let mut both = 0;
            for side in [-1.0f64, 1.0] {
                let o = tcp.position + tcp.rotation * Vector3::new(side * half, y, z);
                let d = tcp.rotation * Vector3::new(-side, 0.0, 0.0);
                if let Some(t) = object.shape.raycast(&object.pose, &o, &d)
                    && t <= half
                {
                    both += 1;
                    let x = side * (half - t);
                    if side < 0.0 {
                        left = Some(left.map_or(x, |l| l.min(x)));
                    } else {
                        right = Some(right.map_or(x, |r| r.max(x)));
                    }
                }
            }
            if both == 2 {
                z_lo = z_lo.min(z);
                z_hi = z_hi.max(z);
            }
        }
    }
    let depth = if z_hi >= z_lo {
        z_hi - z_lo + 0.003
    } else {
        0.0
    };
    let centre = object_centre(object);
    let centre_tcp = tcp
        .rotation
        .inverse_transform_vector(&(centre - tcp.position));
    PadContact {
        left,
        right,
        depth,
        centre_tcp,
    }
}

/// Centre of mass of a body (middle of its axis).
pub fn object_centre(b: &Body) -> Vector3<f64> {
    to_world(&b.pose, &Vector3::new(0.0, 0.0, b.shape.height() / 2.0))
}

/// Why a closing gripper did not hold the object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspFailure {
    /// A pad did not touch the object.
    NoContact,
    /// The pads touched less than [`MIN_CONTACT_DEPTH`] of it.
    TooShallow,
    /// Its centre is more than [`MAX_PAD_OFFSET`] off the pads.
    OffCentre,
    /// A box face is more than [`MAX_FACE_MISALIGNMENT`] off the pads.
    Misaligned,
}

/// The grasp rule: both pads touch, over at least [`MIN_CONTACT_DEPTH`] along the tool axis,
/// the object's centre within [`MAX_PAD_OFFSET`] of the pad centre along the pads, and for a
/// box its faces (for a round body its axis) within [`MAX_FACE_MISALIGNMENT`] of the pads.
pub fn judge_grasp(tcp: &Pose, object: &Body, c: &PadContact) -> Result<(), GraspFailure> {
    if c.width().is_none() {
        return Err(GraspFailure::NoContact);
    }
    if c.depth < MIN_CONTACT_DEPTH {
        return Err(GraspFailure::TooShallow);
    }
    if c.centre_tcp.y.abs() > MAX_PAD_OFFSET {
        return Err(GraspFailure::OffCentre);
    }
    let x_tcp = tcp.rotation * Vector3::x();
    let misaligned = match object.shape {
        // Angle between the box's nearest face normal and the closing axis.
        Shape::Box { .. } => {
            let best = (0..3)
                .map(|k| {
                    (object.pose.rotation * Vector3::ith(k, 1.0))
                        .dot(&x_tcp)
                        .abs()
                })
                .fold(0.0f64, f64::max);
            best.clamp(-1.0, 1.0).acos() > MAX_FACE_MISALIGNMENT
        }
        // A round body's axis must lie across the closing axis.
        _ => axis(object).dot(&x_tcp).abs() > MAX_FACE_MISALIGNMENT.sin(),
    };
    if misaligned {
        return Err(GraspFailure::Misaligned);
    }
    Ok(())
}

/// The pads centre the grasped object along the closing axis and square a box's faces to
/// them; returns the object's new pose.
pub fn centre_in_grasp(tcp: &Pose, object: &Body, c: &PadContact) -> Pose {
    let (l, r) = (c.left.unwrap_or(0.0), c.right.unwrap_or(0.0));
    let shift = tcp.rotation * Vector3::new(-(l + r) / 2.0, 0.0, 0.0);
    let mut pose = object.pose;
    pose.position += shift;
    if let Shape::Box { .. } = object.shape {
        let x_tcp = tcp.rotation * Vector3::x();
        let (mut best, mut axis) = (-1.0, Vector3::x());
        for k in 0..3 {
            let a = object.pose.rotation * Vector3::ith(k, 1.0);
            let d = a.dot(&x_tcp);
            if d.abs() > best {
                best = d.abs();
                axis = a * d.signum();
            }
        }
        if let Some(q) = UnitQuaternion::rotation_between(&axis, &x_tcp) {
            let c0 = object_centre(object) + shift;
            pose.rotation = q * pose.rotation;
            let h = pose.rotation * Vector3::new(0.0, 0.0, object.shape.height() / 2.0);
            pose.position = c0 - h;
        }
    }
    pose
}

/// Push `object` out of `obstacle` along the horizontal direction `dir` in 1 mm steps (at
/// most 15 cm). Returns the distance moved.
pub fn push_out(
    object: &mut Body,
    obj_samples: &[Vector3<f64>],
    obstacle: &Body,
    obs_samples: &[Vector3<f64>],
    dir: &Vector3<f64>,
) -> f64 {
    let mut moved = 0.0;
    while moved < 0.15 && penetrates(object, obj_samples, obstacle, obs_samples) {
        object.pose.position += dir * 0.001;
        moved += 0.001;
    }
    moved
}

/// Turn a body by `angle` about the vertical through its centre.
pub fn twist(b: &mut Body, angle: f64) {
    let c = object_centre(b);
    b.pose.rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle) * b.pose.rotation;
    b.pose.position = c - axis(b) * (b.shape.height() / 2.0);
}

/// Axis of a body (local z in the world).
pub fn axis(b: &Body) -> Vector3<f64> {
    b.pose.rotation * Vector3::z()
}

/// Width of a body across its axis, m.
pub fn width(shape: &Shape) -> f64 {
    match *shape {
        Shape::Box { half_x, half_y, .. } => 2.0 * half_x.min(half_y),
        Shape::Cylinder { radius, .. } => 2.0 * radius,
        Shape::Tube { outer, .. } => 2.0 * outer,
    }
}

/// The tip rule: a standing object taller than [`TIP_RATIO`] × its width, pushed by a hand
/// moving faster than [`TIP_SPEED`] (or pressed from above) at a contact higher than half its
/// height, falls over in the push direction and lies on its side.
pub fn tip_over(b: &mut Body, dir: &Vector3<f64>) {
    let h = b.shape.height();
    let c = object_centre(b);
    let Some(q) = UnitQuaternion::rotation_between(&axis(b), dir) else {
        return;
    };
    b.pose.rotation = q * b.pose.rotation;
    let r = width(&b.shape) / 2.0;
    // Lying on its side: the axis horizontal, the body resting on the table at height r.
    let centre = Vector3::new(c.x + dir.x * h / 2.0, c.y + dir.y * h / 2.0, r);
    b.pose.position = centre - axis(b) * (h / 2.0);
}

/// Snap a released body to its nearest resting orientation: a box onto its most downward
/// face; a round body upright (axis within 45° of vertical), upside down, or on its side.
pub fn rest_orientation(b: &mut Body) {
    let c = object_centre(b);
    let a = axis(b);
    let up = Vector3::z();
    let target = match b.shape {
        Shape::Box { .. } => {
            let (mut best, mut dir) = (-1.0, a);
            for k in 0..3 {
                let v = b.pose.rotation * Vector3::ith(k, 1.0);
                if v.z.abs() > best {
                    best = v.z.abs();
                    dir = v * v.z.signum();
                }
            }
            UnitQuaternion::rotation_between(&dir, &up)
        }
        _ => {
            if a.z.abs() >= std::f64::consts::FRAC_1_SQRT_2 {
                UnitQuaternion::rotation_between(&a, &(up * a.z.signum()))
            } else {
                let mut horizontal = Vector3::new(a.x, a.y, 0.0);
                if horizontal.norm() < 1e-9 {
                    horizontal = Vector3::x();
                }
                UnitQuaternion::rotation_between(&a, &horizontal.normalize())
            }
        }
    };
    if let Some(q) = target {
        b.pose.rotation = q * b.pose.rotation;
    }
    b.pose.position = c - axis(b) * (b.shape.height() / 2.0);
}

/// The fall rule: a released body keeps its horizontal position, snaps to its nearest resting
/// orientation, rises clear of anything it overlaps, and drops straight down in 1 mm steps until the next step would penetrate the
/// table or a fixed body. Returns the drop height.
pub fn fall(b: &mut Body, samples: &[Vector3<f64>], fixed: &[(Body, Vec<Vector3<f64>>)]) -> f64 {
    rest_orientation(b);
    // Start clear of everything (a body released inside a fixture stays where it was).
    let hits = |b: &Body| {
        below_table(b, samples) || fixed.iter().any(|(f, fs)| penetrates(b, samples, f, fs))
    };
    // A body released inside a fixture (stripped against it) first rises until clear: it
    // comes to rest on top of what it hit.
    let mut lifted = 0.0;
    while hits(b) && lifted < 0.2 {
        b.pose.position.z += 0.001;
        lifted += 0.001;
    }
    let mut dropped = 0.0;
    loop {
        let mut next = *b;
        next.pose.position.z -= 0.001;
        if hits(&next) || dropped > 2.0 {
            break;
        }
        *b = next;
        dropped += 0.001;
    }
    dropped
}

/// Lowest point of a round body's rim (the pouring lip) and its tilt from upright, rad.
pub fn pour_lip(b: &Body, radius: f64) -> (Vector3<f64>, f64) {
    let a = axis(b);
    let top = to_world(&b.pose, &Vector3::new(0.0, 0.0, b.shape.height()));
    let z = Vector3::z();
    let in_plane = z - a * z.dot(&a);
    let lip = if in_plane.norm() < 1e-9 {
        top
    } else {
        top - in_plane.normalize() * radius
    };
    (lip, a.z.clamp(-1.0, 1.0).acos())
}

/// A body's pose in another pose's frame: `frame⁻¹ ∘ pose`.
pub fn relative(frame: &Pose, pose: &Pose) -> Pose {
    Pose::new(
        to_local(frame, &pose.position),
        frame.rotation.inverse() * pose.rotation,
    )
}

/// Compose `frame ∘ rel`.
pub fn compose(frame: &Pose, rel: &Pose) -> Pose {
    Pose::new(
        to_world(frame, &rel.position),
        frame.rotation * rel.rotation,
    )
}
