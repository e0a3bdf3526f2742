//! Property tests of the pose vocabulary: round trips and the `⊕`/`⊖` laws, with edge cases
//! near the rotation angle π and at zero rotation.

use nalgebra::{Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;
use shm_types::interpolation::{interpolate_action, interpolate_pose};
use shm_types::normalization::Normalizer;
use shm_types::pose::{
    euler_xyz, from_euler_xyz, rotation_from_6d, rotation_from_vector, rotation_to_6d,
    rotation_to_vector,
};
use shm_types::{Action, Offset, Pose};

fn rotation_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// Rotations including the hard cases: angle 0, tiny, and within 1e-9 of π.
fn any_rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    let axis = (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
        .prop_filter("non-zero axis", |(x, y, z)| x * x + y * y + z * z > 1e-6)
        .prop_map(|(x, y, z)| Unit::new_normalize(Vector3::new(x, y, z)));
    let angle = prop_oneof![
        Just(0.0),
        0.0f64..1e-6,
        0.0f64..std::f64::consts::PI,
        (std::f64::consts::PI - 1e-6)..std::f64::consts::PI,
        Just(std::f64::consts::PI),
    ];
    (axis, angle).prop_map(|(axis, angle)| UnitQuaternion::from_axis_angle(&axis, angle))
}

fn any_pose() -> impl Strategy<Value = Pose> {
    ((-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0), any_rotation())
        .prop_map(|((x, y, z), r)| Pose::new(Vector3::new(x, y, z), r))
}

fn any_action() -> impl Strategy<Value = Action> {
    (any_pose(), 0.0f64..1.0).prop_map(|(p, g)| Action::new(p, g))
}

proptest! {
    // A fixed seed: every run checks the same cases, and a failure reproduces.
    #![proptest_config(ProptestConfig {
        cases: 2000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x504f_5345),
        ..ProptestConfig::default()
    })]

    #[test]
    fn rotation_vector_round_trip(q in any_rotation()) {
        let v = rotation_to_vector(&q);
        prop_assert!(v.norm() <= std::f64::consts::PI + 1e-12);
        let back = rotation_from_vector(&v);
        prop_assert!(rotation_distance(&q, &back) < 1e-9);
    }

    #[test]
    fn rtde_round_trip(p in any_pose()) {
        let back = Pose::from_rtde(&p.to_rtde());
        prop_assert!((back.position - p.position).norm() < 1e-12);
        prop_assert!(rotation_distance(&back.rotation, &p.rotation) < 1e-9);
    }

    #[test]
    fn rotation_matrix_round_trip(q in any_rotation()) {
        let m = q.to_rotation_matrix();
        let back = UnitQuaternion::from_rotation_matrix(&m);
        prop_assert!(rotation_distance(&q, &back) < 1e-9);
    }

    #[test]
    fn rotation_6d_round_trip(q in any_rotation()) {
        let r6 = rotation_to_6d(&q);
        let back = rotation_from_6d(&r6).expect("orthonormal 6D is never degenerate");
        prop_assert!(rotation_distance(&q, &back) < 1e-9);
    }

    #[test]
    fn rotation_6d_orthonormalises_noisy_input(q in any_rotation(), noise in prop::array::uniform6(-0.05f64..0.05)) {
        let mut r6 = rotation_to_6d(&q);
        for i in 0..6 { r6[i] += noise[i]; }
        let back = rotation_from_6d(&r6).expect("small noise keeps the columns independent");
        // The result is a proper rotation close to the original.
        prop_assert!((back.into_inner().norm() - 1.0).abs() < 1e-12);
        prop_assert!(rotation_distance(&q, &back) < 0.2);
    }

    #[test]
    fn policy_vector_round_trip(a in any_action()) {
        let v = a.to_policy();
        let back = Action::from_policy(&v).expect("finite, orthonormal");
        prop_assert!((back.pose.position - a.pose.position).norm() < 1e-6);
        prop_assert!(rotation_distance(&back.pose.rotation, &a.pose.rotation) < 1e-5);
        prop_assert!((back.gripper - a.gripper).abs() < 1e-6);
    }

    #[test]
    fn oplus_ominus_law(a in any_action(), b in any_action()) {
        let d = Offset::between(&a, &b);
        let c = d.apply(&a);
        prop_assert!((c.pose.position - b.pose.position).norm() < 1e-9);
        prop_assert!(rotation_distance(&c.pose.rotation, &b.pose.rotation) < 1e-9);
        prop_assert_eq!(c.gripper, b.gripper);
    }

    #[test]
    fn offset_composition_and_inverse(a in any_action(), u in any_action(), v in any_action(), w in any_action()) {
        let b1 = Offset::between(&u, &v);
        let b2 = Offset::between(&v, &w);
        let step = b2.apply(&b1.apply(&a));
        let once = b1.then(&b2).apply(&a);
        prop_assert!((step.pose.position - once.pose.position).norm() < 1e-9);
        prop_assert!(rotation_distance(&step.pose.rotation, &once.pose.rotation) < 1e-9);
        let undone = b1.inverse().apply_to_pose(&b1.apply_to_pose(&a.pose));
        prop_assert!((undone.position - a.pose.position).norm() < 1e-9);
        prop_assert!(rotation_distance(&undone.rotation, &a.pose.rotation) < 1e-9);
    }

    #[test]
    fn offset_vector_round_trip(q in any_rotation(), t in prop::array::uniform3(-0.5f64..0.5)) {
        let o = Offset { translation: Vector3::from(t), rotation: q, gripper: None };
        let back = Offset::from_vector(&o.to_vector(), None);
        prop_assert!((back.translation - o.translation).norm() < 1e-12);
        prop_assert!(rotation_distance(&back.rotation, &o.rotation) < 1e-9);
    }

    #[test]
    fn euler_xyz_round_trip(q in any_rotation()) {
        let back = from_euler_xyz(&euler_xyz(&q));
        prop_assert!(rotation_distance(&q, &back) < 1e-7);
    }

    #[test]
    fn interpolation_end_points_and_midpoint(a in any_pose(), b in any_pose()) {
        let p0 = interpolate_pose(&a, &b, 0.0);
        let p1 = interpolate_pose(&a, &b, 1.0);
        prop_assert!((p0.position - a.position).norm() < 1e-12);
        prop_assert!(rotation_distance(&p0.rotation, &a.rotation) < 1e-9);
        prop_assert!((p1.position - b.position).norm() < 1e-12);
        prop_assert!(rotation_distance(&p1.rotation, &b.rotation) < 1e-9);
        // Out-of-range fractions clamp; the midpoint lies between, on the shortest arc.
        let total = rotation_distance(&a.rotation, &b.rotation);
        let mid = interpolate_pose(&a, &b, 0.5);
        if total < std::f64::consts::PI - 1e-6 {
            prop_assert!((rotation_distance(&a.rotation, &mid.rotation) - total / 2.0).abs() < 1e-7);
        }
        prop_assert!(((mid.position - a.position).norm() - (b.position - a.position).norm() / 2.0).abs() < 1e-9);
        let clamped = interpolate_pose(&a, &b, 7.0);
        prop_assert!((clamped.position - b.position).norm() < 1e-12);
    }

    #[test]
    fn action_interpolation_gripper(a in any_action(), b in any_action(), s in 0.0f64..1.0) {
        let m = interpolate_action(&a, &b, s);
        prop_assert!((m.gripper - (a.gripper + (b.gripper - a.gripper) * s)).abs() < 1e-12);
    }

    #[test]
    fn normalisation_inverse(rows in prop::collection::vec(prop::array::uniform4(-10.0f32..10.0), 1..20)) {
        let n = Normalizer::<4>::fit(rows.iter()).expect("finite rows");
        for r in &rows {
            let y = n.normalize(r);
            for (i, v) in y.iter().enumerate() {
                if n.max[i] - n.min[i] >= shm_types::normalization::MIN_RANGE {
                    prop_assert!(*v >= -1.0 - 1e-5 && *v <= 1.0 + 1e-5);
                }
            }
            let back = n.denormalize(&y);
            for i in 0..4 { prop_assert!((back[i] - r[i]).abs() < 1e-4); }
        }
    }
}

#[test]
fn zero_rotation_vector_is_identity() {
    let q = rotation_from_vector(&Vector3::zeros());
    assert_eq!(q.angle(), 0.0);
    assert_eq!(
        rotation_to_vector(&UnitQuaternion::identity()),
        Vector3::zeros()
    );
}

#[test]
fn rotation_vector_at_pi_has_length_pi() {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let v = rotation_to_vector(&q);
    assert!((v.norm() - std::f64::consts::PI).abs() < 1e-12);
    // Both signs of the axis describe the same rotation at π.
    let back = rotation_from_vector(&(-v));
    assert!(q.angle_to(&back) < 1e-12);
}

#[test]
fn degenerate_6d_is_rejected() {
    assert!(rotation_from_6d(&[0.0; 6]).is_none());
    assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_none());
    assert!(rotation_from_6d(&[f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]).is_none());
    assert!(Action::from_policy(&[f32::NAN; 10]).is_none());
}

#[test]
fn offset_rotates_about_world_axes() {
    // A 90° world-z offset turns the tool's x axis (pointing at world y after a first 90° about
    // world z) further to world −x: left multiplication, world-fixed axes.
    let a = Action::new(
        Pose::new(
            Vector3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        ),
        0.5,
    );
    let b = Offset {
        translation: Vector3::new(0.0, 0.0, 0.01),
        rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        gripper: None,
    };
    let c = b.apply(&a);
    let x_tool = c.pose.rotation * Vector3::x();
    assert!((x_tool - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    assert!((c.pose.position.z - 0.31).abs() < 1e-12);
    assert_eq!(c.gripper, 0.5);
    assert!(Offset::identity().is_identity(0.0));
}

#[test]
fn constant_dimension_normalises_without_division_by_zero() {
    let n = Normalizer::<2>::fit([[1.0, 5.0], [2.0, 5.0]].iter()).unwrap();
    let y = n.normalize(&[1.5, 5.0]);
    assert!((y[0] - 0.0).abs() < 1e-6);
    assert_eq!(y[1], 0.0);
    assert_eq!(n.denormalize(&y)[1], 5.0);
    assert!(Normalizer::<1>::fit([[f32::NAN]].iter()).is_none());
    assert!(Normalizer::<1>::fit(std::iter::empty()).is_none());
}

#[test]
fn widened_fit_bounds_the_amplification_of_a_dimension_that_barely_moves() {
    use shm_types::normalization::FIT_MIN_RANGE;
    // A wrist turned about x: the rotation entry r1 stays within 1.3e-3 of 0 in the data, the
    // position moves 0.2 m.
    let rows = [[0.0f32, -0.0013], [0.2, 0.0]];
    let raw = Normalizer::<2>::fit(rows.iter()).unwrap();
    let wide = raw.widened(FIT_MIN_RANGE);
    // The wide dimension is untouched.
    assert_eq!((wide.min[0], wide.max[0]), (raw.min[0], raw.max[0]));
    // The narrow one is FIT_MIN_RANGE wide, centred where the data was.
    assert!((wide.max[1] - wide.min[1] - FIT_MIN_RANGE).abs() < 1e-6);
    assert!((0.5 * (wide.min[1] + wide.max[1]) + 0.00065).abs() < 1e-6);
    // A tracking error of 0.01 in r1: far outside [−1, 1] before, 0.2 from the centre after.
    let off = [0.1, -0.00065 + 0.01];
    assert!(raw.normalize(&off)[1] > 10.0);
    assert!((wide.normalize(&off)[1] - 0.2).abs() < 1e-4);
    // And the widened map still round-trips.
    let back = wide.denormalize(&wide.normalize(&off));
    assert!((back[1] - off[1]).abs() < 1e-6);
}
