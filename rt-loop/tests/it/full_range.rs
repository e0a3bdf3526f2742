//! The nudge filter and the envelope over the whole f64 range, not only plausible poses: device
//! positions and rotations, desired poses and offsets drawn from every f64 (huge, tiny,
//! subnormal, infinite, NaN). Whatever comes in, what goes out is finite and within its
//! bounds: the offset within the filter's size and slew limits, the command inside the
//! workspace box, no faster than the speed limit, no harsher than the acceleration limit.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rt_loop::envelope::{Envelope, EnvelopeConfig};
use rt_loop::nudge_filter::{NudgeFilter, NudgeFilterConfig};
use rt_loop::nudge_packet::NudgeSample;
use shm_types::Pose;
use shm_types::offset::Offset;

/// Any f64: proptest's `f64::ANY` covers normal, subnormal, zero, infinite and NaN values.
fn any_f64() -> impl Strategy<Value = f64> {
    proptest::num::f64::ANY
}

fn any_vector() -> impl Strategy<Value = Vector3<f64>> {
    (any_f64(), any_f64(), any_f64()).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// A unit quaternion normalised from four arbitrary f64 (NaN where they cannot be).
fn any_rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    (any_f64(), any_f64(), any_f64(), any_f64()).prop_map(|(w, i, j, k)| {
        UnitQuaternion::new_unchecked(Quaternion::new(w, i, j, k).normalize())
    })
}

fn finite_offset(b: &Offset) -> bool {
    b.translation.iter().all(|v| v.is_finite()) && b.rotation.coords.iter().all(|v| v.is_finite())
}

proptest! {
    // A fixed seed: every run checks the same cases, and a failure reproduces.
    #![proptest_config(ProptestConfig {
        cases: 512,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x4655_4c4c),
        ..ProptestConfig::default()
    })]

    #[test]
    fn the_filter_stays_finite_and_bounded_for_any_device_input(
        samples in proptest::collection::vec(
            (any_vector(), any_rotation(), any::<bool>(), any::<bool>()),
            1..40,
        ),
    ) {
        let cfg = NudgeFilterConfig::default();
        let mut f = NudgeFilter::new(cfg);
        let max_dt = cfg.max_translation_rate * cfg.dt();
        for (position, rotation, button, present) in samples {
            let before = *f.offset();
            let s = NudgeSample { received_ns: 0, button, position, rotation, gripper: None };
            f.tick(present.then_some(&s));
            let b = *f.offset();
            prop_assert!(finite_offset(&b), "offset {b:?} after {s:?}");
            prop_assert!(b.translation.norm() <= cfg.max_translation + 1e-12);
            prop_assert!(b.angle() <= cfg.max_rotation + 1e-9);
            prop_assert!((b.translation - before.translation).norm() <= max_dt + 1e-12);
        }
    }

    #[test]
    fn the_envelope_commands_a_bounded_finite_pose_for_any_target(
        targets in proptest::collection::vec((any_vector(), any_rotation()), 1..40),
        offsets in proptest::collection::vec((any_vector(), any_rotation()), 1..10),
    ) {
        let cfg = EnvelopeConfig::default();
        let start = Pose::new(Vector3::new(0.0, -0.7, 0.3), UnitQuaternion::identity());
        let mut env = Envelope::new(cfg, start);
        let dt = 0.008;
        let mut last = start;
        let mut velocity = Vector3::zeros();
        for (position, rotation) in targets {
            let cmd = env.limit(&Pose::new(position, rotation), dt);
            prop_assert!(cmd.is_finite(), "command {cmd:?}");
            prop_assert!(cfg.contains(&cmd.position), "outside the box: {cmd:?}");
            let v = (cmd.position - last.position) / dt;
            prop_assert!(v.norm() <= cfg.max_speed * (1.0 + 1e-9), "speed {}", v.norm());
            prop_assert!(
                (v - velocity).norm() <= cfg.max_acceleration * dt * (1.0 + 1e-6) + 1e-9,
                "acceleration {}",
                (v - velocity).norm() / dt
            );
            prop_assert!(
                cmd.rotation.angle_to(&last.rotation) <= cfg.max_angular_speed * dt * (1.0 + 1e-9),
                "angular speed"
            );
            last = cmd;
            velocity = v;
        }
        for (translation, rotation) in offsets {
            let mut b = Offset { translation, rotation, gripper: None };
            env.clamp_offset(&mut b);
            prop_assert!(finite_offset(&b), "offset {b:?}");
            prop_assert!(b.translation.norm() <= cfg.max_offset_translation * (1.0 + 1e-12));
            prop_assert!(b.angle() <= cfg.max_offset_rotation + 1e-9);
        }
    }
}
