//! Solid primitives of the tabletop: boxes, cylinders and tubes (hollow cylinders with a
//! floor), each in its own frame with the origin at the centre of its base and local z along
//! its axis. Every shape answers the same four questions: does it contain a point, where does
//! a ray first hit it, how far is a point from its surface, and which points sample its
//! surface (for contact tests).

use nalgebra::Vector3;
use shm_types::pose::Pose;

/// A solid primitive in its own frame (origin at the base centre, z up along the axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box: half extents along x and y, full height along z (z ∈ [0, height]).
    Box {
        /// Half extent along local x, m.
        half_x: f64,
        /// Half extent along local y, m.
        half_y: f64,
        /// Height along local z, m.
        height: f64,
    },
    /// A solid cylinder, z ∈ [0, height].
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Height, m.
        height: f64,
    },
    /// A hollow cylinder open at the top with a floor: a cup or a housing.
    Tube {
        /// Outer radius, m.
        outer: f64,
        /// Inner (bore) radius, m.
        inner: f64,
        /// Height, m.
        height: f64,
        /// Floor thickness, m (the bore runs from `floor` to `height`).
        floor: f64,
    },
}

/// World point → shape frame.
pub fn to_local(pose: &Pose, p: &Vector3<f64>) -> Vector3<f64> {
    pose.rotation.inverse_transform_vector(&(p - pose.position))
}

/// Shape frame → world point.
pub fn to_world(pose: &Pose, p: &Vector3<f64>) -> Vector3<f64> {
    pose.rotation.transform_vector(p) + pose.position
}

/// Ray against a vertical (local z) cylinder wall of radius `r`, z in `[z0, z1]`: entry or
/// exit hits with t > `t_min`.
fn wall_hits(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, z0: f64, z1: f64, best: &mut f64) {
    let a = d.x * d.x + d.y * d.y;
    if a < 1e-18 {
        return;
    }
    let b = 2.0 * (o.x * d.x + o.y * d.y);
    let c = o.x * o.x + o.y * o.y - r * r;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return;
    }
    let s = disc.sqrt();
    for t in [(-b - s) / (2.0 * a), (-b + s) / (2.0 * a)] {
        if t > 1e-9 && t < *best {
            let z = o.z + t * d.z;
            if z >= z0 && z <= z1 {
                *best = t;
            }
        }
    }
}

/// Ray against the disc or ring `r_in ≤ ρ ≤ r_out` in the plane local z = `z`.
fn disc_hit(o: &Vector3<f64>, d: &Vector3<f64>, z: f64, r_in: f64, r_out: f64, best: &mut f64) {
    if d.z.abs() < 1e-18 {
        return;
    }
    let t = (z - o.z) / d.z;
    if t > 1e-9 && t < *best {
        let x = o.x + t * d.x;
        let y = o.y + t * d.y;
        let rho2 = x * x + y * y;
        if rho2 <= r_out * r_out && rho2 >= r_in * r_in {
            *best = t;
        }
    }
}

impl Shape {
    /// Whether the local point lies inside the solid (boundary included).
    pub fn contains_local(&self, p: &Vector3<f64>) -> bool {
        match *self {
            Shape::Box {
                half_x,
                half_y,
                height,
            } => p.x.abs() <= half_x && p.y.abs() <= half_y && p.z >= 0.0 && p.z <= height,
            Shape::Cylinder { radius, height } => {
                p.z >= 0.0 && p.z <= height && p.x * p.x + p.y * p.y <= radius * radius
            }
            Shape::Tube {
                outer,
                inner,
                height,
                floor,
            } => {
                let rho2 = p.x * p.x + p.y * p.y;
                p.z >= 0.0
                    && p.z <= height
                    && rho2 <= outer * outer
                    && (rho2 >= inner * inner || p.z <= floor)
            }
        }
    }

    /// Whether the world point lies inside the shape placed at `pose`.
    pub fn contains(&self, pose: &Pose, p: &Vector3<f64>) -> bool {
        self.contains_local(&to_local(pose, p))
    }

    /// First hit of the local ray `o + t·d` (t > 0) with the surface, if any.
    pub fn raycast_local(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let mut best = f64::INFINITY;
        match *self {
            Shape::Box {
                half_x,
                half_y,
                height,
            } => {
                let lo = [-half_x, -half_y, 0.0];
                let hi = [half_x, half_y, height];
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                for k in 0..3 {
                    if d[k].abs() < 1e-18 {
                        if o[k] < lo[k] || o[k] > hi[k] {
                            return None;
                        }
                    } else {
                        let a = (lo[k] - o[k]) / d[k];
                        let b = (hi[k] - o[k]) / d[k];
                        t0 = t0.max(a.min(b));
                        t1 = t1.min(a.max(b));
                    }
                }
                if t0 <= t1 && t0 > 1e-9 {
                    best = t0;
                }
            }
            Shape::Cylinder { radius, height } => {
                wall_hits(o, d, radius, 0.0, height, &mut best);
                disc_hit(o, d, 0.0, 0.0, radius, &mut best);
                disc_hit(o, d, height, 0.0, radius, &mut best);
            }
            Shape::Tube {
                outer,
                inner,
                height,
                floor,
            } => {
                wall_hits(o, d, outer, 0.0, height, &mut best);
                wall_hits(o, d, inner, floor, height, &mut best);
                disc_hit(o, d, 0.0, 0.0, outer, &mut best);
                disc_hit(o, d, height, inner, outer, &mut best);
                disc_hit(o, d, floor, 0.0, inner, &mut best);
            }
        }
        best.is_finite().then_some(best)
    }

    /// First hit of the world ray `o + t·d` with the shape placed at `pose`.
    pub fn raycast(&self, pose: &Pose, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let lo = to_local(pose, o);
        let ld = pose.rotation.inverse_transform_vector(d);
        self.raycast_local(&lo, &ld)
    }

    /// Distance from a local point to the surface (unsigned).
    pub fn surface_distance_local(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            Shape::Box {
                half_x,
                half_y,
                height,
            } => {
                let c = Vector3::new(p.x, p.y, p.z - height / 2.0);
                box_sdf(&c, &Vector3::new(half_x, half_y, height / 2.0)).abs()
            }
            Shape::Cylinder { radius, height } => {
                cyl_sdf(p.x.hypot(p.y), p.z, 0.0, radius, 0.0, height).abs()
            }
            Shape::Tube {
                outer,
                inner,
                height,
                floor,
            } => {
                let rho = p.x.hypot(p.y);
                let wall = cyl_sdf(rho, p.z, inner, outer, 0.0, height);
                let base = cyl_sdf(rho, p.z, 0.0, outer, 0.0, floor);
                wall.min(base).abs()
            }
        }
    }

    /// Distance from a world point to the surface of the shape placed at `pose`.
    pub fn surface_distance(&self, pose: &Pose, p: &Vector3<f64>) -> f64 {
        self.surface_distance_local(&to_local(pose, p))
    }

    /// Radius of a sphere about the local point (0, 0, height/2) that encloses the shape.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Box {
                half_x,
                half_y,
                height,
            } => (half_x * half_x + half_y * half_y + height * height / 4.0).sqrt(),
            Shape::Cylinder { radius, height } => (radius * radius + height * height / 4.0).sqrt(),
            Shape::Tube { outer, height, .. } => (outer * outer + height * height / 4.0).sqrt(),
        }
    }

    /// Height along the local axis, m.
    pub fn height(&self) -> f64 {
        match *self {
            Shape::Box { height, .. }
            | Shape::Cylinder { height, .. }
            | Shape::Tube { height, .. } => height,
        }
    }

    /// Points on the outer surface, local frame (corners, edges, face centres; rims for round
    /// shapes), used to test contact against other solids.
    pub fn surface_samples(&self) -> Vec<Vector3<f64>> {
        let mut out = Vec::new();
        match *self {
            Shape::Box {
                half_x,
                half_y,
                height,
            } => {
                const N: usize = 7;
                let f = |i: usize| i as f64 / (N - 1) as f64;
                for i in 0..N {
                    for j in 0..N {
                        for k in 0..N {
                            let edge = |v: usize| v == 0 || v == N - 1;
                            if edge(i) || edge(j) || edge(k) {
                                out.push(Vector3::new(
                                    (2.0 * f(i) - 1.0) * half_x,
                                    (2.0 * f(j) - 1.0) * half_y,
                                    f(k) * height,
                                ));
                            }
                        }
                    }
                }
            }
            Shape::Cylinder {
                radius: r,
                height: h,
            }
            | Shape::Tube {
                outer: r,
                height: h,
                ..
            } => {
                for a in 0..24 {
                    let phi = a as f64 * std::f64::consts::TAU / 24.0;
                    for k in 0..=6 {
                        out.push(Vector3::new(
                            r * phi.cos(),
                            r * phi.sin(),
                            h * k as f64 / 6.0,
                        ));
                    }
                    for f in [0.35, 0.7] {
                        out.push(Vector3::new(f * r * phi.cos(), f * r * phi.sin(), 0.0));
                    }
                }
                out.push(Vector3::new(0.0, 0.0, 0.0));
                if matches!(self, Shape::Cylinder { .. }) {
                    out.push(Vector3::new(0.0, 0.0, h));
                }
            }
        }
        out
    }
}

fn box_sdf(p: &Vector3<f64>, half: &Vector3<f64>) -> f64 {
    let q = p.abs() - half;
    let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
    outside + q.x.max(q.y).max(q.z).min(0.0)
}

/// Signed distance to the solid ring `r0 ≤ ρ ≤ r1`, `z0 ≤ z ≤ z1` (2-D in ρ, z).
fn cyl_sdf(rho: f64, z: f64, r0: f64, r1: f64, z0: f64, z1: f64) -> f64 {
    let cr = (r0 + r1) / 2.0;
    let hr = (r1 - r0) / 2.0;
    let cz = (z0 + z1) / 2.0;
    let hz = (z1 - z0) / 2.0;
    let qx = (rho - cr).abs() - hr;
    let qz = (z - cz).abs() - hz;
    qx.max(0.0).hypot(qz.max(0.0)) + qx.max(qz).min(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_top_of_box_and_cylinder() {
        let o = Vector3::new(0.0, 0.0, 1.0);
        let d = Vector3::new(0.0, 0.0, -1.0);
        let b = Shape::Box {
            half_x: 0.1,
            half_y: 0.1,
            height: 0.2,
        };
        assert!((b.raycast_local(&o, &d).unwrap() - 0.8).abs() < 1e-12);
        let c = Shape::Cylinder {
            radius: 0.05,
            height: 0.1,
        };
        assert!((c.raycast_local(&o, &d).unwrap() - 0.9).abs() < 1e-12);
        let t = Shape::Tube {
            outer: 0.05,
            inner: 0.04,
            height: 0.1,
            floor: 0.01,
        };
        // Straight down the bore onto the floor.
        assert!((t.raycast_local(&o, &d).unwrap() - 0.99).abs() < 1e-12);
        let side = Vector3::new(1.0, 0.0, 0.05);
        assert!(
            (t.raycast_local(&side, &Vector3::new(-1.0, 0.0, 0.0))
                .unwrap()
                - 0.95)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn surface_distance_and_containment_agree() {
        let t = Shape::Tube {
            outer: 0.05,
            inner: 0.04,
            height: 0.1,
            floor: 0.01,
        };
        assert!(t.contains_local(&Vector3::new(0.045, 0.0, 0.05)));
        assert!(!t.contains_local(&Vector3::new(0.0, 0.0, 0.05)));
        assert!((t.surface_distance_local(&Vector3::new(0.0, 0.0, 0.05)) - 0.04).abs() < 1e-12);
        assert!((t.surface_distance_local(&Vector3::new(0.0, 0.0, 0.012)) - 0.002).abs() < 1e-12);
    }
}
