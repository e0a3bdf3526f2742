//! UR10 (CB3) kinematics from the standard DH table: forward kinematics, the closed-form
//! inverse (up to eight solutions), and the solution nearest to a reference configuration.
//!
//! Poses are the flange (TCP offset zero) in the controller's base frame, as RTDE reports
//! `actual_TCP_pose`: `[x, y, z, rx, ry, rz]` with a rotation vector.

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// UR10 CB3 DH `d` (m).
pub const D: [f64; 6] = [0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922];
/// UR10 CB3 DH `a` (m).
pub const A: [f64; 6] = [0.0, -0.612, -0.5723, 0.0, 0.0, 0.0];
/// UR10 DH `alpha` (rad).
pub const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
/// Joint speed limits (rad/s): base and shoulder 120°/s, the others 180°/s.
pub const JOINT_SPEED_LIMIT: [f64; 6] = [2.094, 2.094, PI, PI, PI, PI];
/// Joint position limits (rad): ±360° on every joint.
pub const JOINT_POSITION_LIMIT: f64 = TAU;

/// A joint configuration, rad.
pub type Joints = [f64; 6];

fn dh(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        a * ct,
        st,
        ct * ca,
        -ct * sa,
        a * st,
        0.0,
        sa,
        ca,
        d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// Flange transform in the base frame.
pub fn forward_matrix(q: &Joints) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for i in 0..6 {
        t *= dh(q[i], D[i], A[i], ALPHA[i]);
    }
    t
}

/// Flange pose `[x, y, z, rx, ry, rz]` (rotation vector, angle in [0, π]).
pub fn forward(q: &Joints) -> [f64; 6] {
    matrix_to_pose(&forward_matrix(q))
}

/// A homogeneous transform to `[x, y, z, rx, ry, rz]`.
pub fn matrix_to_pose(t: &Matrix4<f64>) -> [f64; 6] {
    let r: Matrix3<f64> = t.fixed_view::<3, 3>(0, 0).into_owned();
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let v = q.scaled_axis();
    [t[(0, 3)], t[(1, 3)], t[(2, 3)], v.x, v.y, v.z]
}

/// `[x, y, z, rx, ry, rz]` to a homogeneous transform.
pub fn pose_to_matrix(p: &[f64; 6]) -> Matrix4<f64> {
    let r = Rotation3::from_scaled_axis(Vector3::new(p[3], p[4], p[5]));
    let mut t = Matrix4::identity();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    t[(0, 3)] = p[0];
    t[(1, 3)] = p[1];
    t[(2, 3)] = p[2];
    t
}

/// Position (m) and rotation (rad) distance between two poses.
pub fn pose_error(a: &[f64; 6], b: &[f64; 6]) -> (f64, f64) {
    let ta = pose_to_matrix(a);
    let tb = pose_to_matrix(b);
    let dp = (ta.fixed_view::<3, 1>(0, 3) - tb.fixed_view::<3, 1>(0, 3)).norm();
    let ra = Rotation3::from_matrix_unchecked(ta.fixed_view::<3, 3>(0, 0).into_owned());
    let rb = Rotation3::from_matrix_unchecked(tb.fixed_view::<3, 3>(0, 0).into_owned());
    // The angle from the quaternion's vector part: accurate near zero (acos of the trace is
    // not, and is NaN when rounding pushes the trace past 3).
    let rel = UnitQuaternion::from_rotation_matrix(&(ra.inverse() * rb));
    (dp, 2.0 * rel.imag().norm().atan2(rel.w.abs()))
}

fn wrap(x: f64) -> f64 {
    let mut y = (x + PI).rem_euclid(TAU) - PI;
    if y <= -PI {
        y += TAU;
    }
    y
}

/// Closed-form inverse kinematics: every solution (at most eight, angles in (−π, π]) whose
/// forward kinematics reproduces `pose` within 1e-6 m / 1e-6 rad. `q6_hint` picks the last
/// joint where the wrist is singular. Empty when the pose is out of reach.
pub fn inverse_all(pose: &[f64; 6], q6_hint: f64) -> heapless::Vec<Joints, 8> {
    let t = pose_to_matrix(pose);
    let mut out = heapless::Vec::new();
    let (d1, d4, d5, d6, a2, a3) = (D[0], D[3], D[4], D[5], A[1], A[2]);
    // Wrist centre (joint 5 origin) projected: p5 = p - d6 * z.
    let p5x = t[(0, 3)] - d6 * t[(0, 2)];
    let p5y = t[(1, 3)] - d6 * t[(1, 2)];
    let r = (p5x * p5x + p5y * p5y).sqrt();
    if r < d4.abs() {
        return out;
    }
    let phi = p5y.atan2(p5x);
    let psi = (d4 / r).clamp(-1.0, 1.0).acos();
    for q1 in [phi + psi + FRAC_PI_2, phi - psi + FRAC_PI_2] {
        let (s1, c1) = q1.sin_cos();
        let c5 = ((t[(0, 3)] * s1 - t[(1, 3)] * c1 - d4) / d6).clamp(-1.0, 1.0);
        let q5a = c5.acos();
        for q5 in [q5a, -q5a] {
            let s5 = q5.sin();
            let q6 = if s5.abs() < 1e-9 {
                q6_hint
            } else {
                let y = (-t[(0, 1)] * s1 + t[(1, 1)] * c1) / s5;
                let x = (t[(0, 0)] * s1 - t[(1, 0)] * c1) / s5;
                y.atan2(x)
            };
            // T14 = inv(T01) * T * inv(T45 * T56): the planar 3R chain.
            let t01 = dh(q1, d1, 0.0, ALPHA[0]);
            let t45 = dh(q5, d5, 0.0, ALPHA[4]);
            let t56 = dh(q6, d6, 0.0, ALPHA[5]);
            let (Some(i01), Some(i46)) = (t01.try_inverse(), (t45 * t56).try_inverse()) else {
                continue;
            };
            let t14 = i01 * t * i46;
            let px = t14[(0, 3)];
            let py = t14[(1, 3)];
            let c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
            if c3.abs() > 1.0 + 1e-9 {
                continue;
            }
            let q3a = c3.clamp(-1.0, 1.0).acos();
            for q3 in [q3a, -q3a] {
                let q2 = py.atan2(px) - (a3 * q3.sin()).atan2(a2 + a3 * q3.cos());
                // joint 4 from the remaining rotation of T14 (the x axis of frame 3→4 chain)
                let q234 = t14[(1, 0)].atan2(t14[(0, 0)]);
                let q4 = q234 - q2 - q3;
                let q = [wrap(q1), wrap(q2), wrap(q3), wrap(q4), wrap(q5), wrap(q6)];
                let (dp, dr) = pose_error(&forward(&q), pose);
                if dp < 1e-6 && dr < 1e-6 && !out.iter().any(|s: &Joints| same(s, &q)) {
                    let _ = out.push(q);
                }
            }
        }
    }
    out
}

fn same(a: &Joints, b: &Joints) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

/// The inverse-kinematics solution nearest (in joint space, each joint shifted by whole turns
/// within ±360°) to `near`; `None` when `pose` is out of reach.
pub fn inverse_near(pose: &[f64; 6], near: &Joints) -> Option<Joints> {
    let mut best: Option<(f64, Joints)> = None;
    for s in inverse_all(pose, near[5]) {
        let mut q = s;
        for j in 0..6 {
            let k = ((near[j] - q[j]) / TAU).round();
            q[j] += k * TAU;
            if q[j].abs() > JOINT_POSITION_LIMIT {
                q[j] -= k.signum() * TAU;
            }
        }
        let d: f64 = q.iter().zip(near).map(|(a, b)| (a - b) * (a - b)).sum();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, q));
        }
    }
    best.map(|(_, q)| q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_configuration_matches_the_dh_table() {
        let p = forward(&[0.0; 6]);
        // Arm stretched along −x: x = a2 + a3, y = −(d4 + d6), z = d1 − d5.
        assert!((p[0] - (A[1] + A[2])).abs() < 1e-12);
        assert!((p[1] + (D[3] + D[5])).abs() < 1e-12);
        assert!((p[2] - (D[0] - D[4])).abs() < 1e-12);
    }

    #[test]
    fn inverse_recovers_the_configuration() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 * PI - PI
        };
        for _ in 0..300 {
            let q: Joints = [rnd(), rnd(), rnd(), rnd(), rnd(), rnd()];
            let pose = forward(&q);
            let sols = inverse_all(&pose, q[5]);
            assert!(!sols.is_empty(), "no solution for a reachable pose {q:?}");
            let near = inverse_near(&pose, &q).expect("reachable");
            assert!(
                near.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6),
                "{near:?} vs {q:?}"
            );
        }
    }

    #[test]
    fn far_pose_has_no_solution() {
        assert!(inverse_near(&[2.0, 0.0, 0.5, 0.0, PI, 0.0], &[0.0; 6]).is_none());
    }
}
