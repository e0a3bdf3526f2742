//! The nudge filter against the equations of the paper §IV-C.

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use rt_loop::nudge_filter::{NudgeFilter, NudgeFilterConfig};
use rt_loop::nudge_packet::NudgeSample;
use shm_types::{Action, Pose};

fn sample(button: bool, position: Vector3<f64>, rotation: UnitQuaternion<f64>) -> NudgeSample {
    NudgeSample {
        received_ns: 0,
        button,
        position,
        rotation,
        gripper: None,
    }
}

fn unlimited() -> NudgeFilterConfig {
    NudgeFilterConfig {
        max_translation_rate: 1e6,
        max_rotation_rate: 1e6,
        max_translation: 10.0,
        max_rotation: 3.0,
        ..NudgeFilterConfig::default()
    }
}

#[test]
fn step_response_follows_the_first_order_equation() {
    let cfg = NudgeFilterConfig {
        gamma: 2.0,
        tau_s: 0.2,
        ..unlimited()
    };
    let mut f = NudgeFilter::new(cfg);
    let origin = Vector3::new(0.3, -0.1, 0.5);
    let q0 = UnitQuaternion::from_euler_angles(0.2, -0.4, 1.0);
    f.tick(Some(&sample(true, origin, q0))); // press: reference cached, Δp = 0
    assert!(f.offset().translation.norm() < 1e-15);
    let d = Vector3::new(0.02, -0.01, 0.005);
    let alpha = cfg.alpha();
    for n in 1..=30 {
        f.tick(Some(&sample(true, origin + d, q0)));
        let expected = d * cfg.gamma * (1.0 - (1.0 - alpha).powi(n));
        assert!(
            (f.offset().translation - expected).norm() < 1e-12,
            "tick {n}"
        );
    }
    // The discrete filter's time constant −dt/ln(1−α) lies within one tick above τ.
    let tc = -cfg.dt() / (1.0 - alpha).ln();
    assert!(
        tc >= cfg.tau_s && tc <= cfg.tau_s + cfg.dt(),
        "time constant {tc}"
    );
    assert!(f.mask() && f.is_active());
}

#[test]
fn rotation_is_about_world_fixed_axes() {
    let cfg = NudgeFilterConfig {
        gamma: 0.5,
        tau_s: 0.0,
        ..unlimited()
    };
    let mut f = NudgeFilter::new(cfg);
    let r_ref = UnitQuaternion::from_euler_angles(0.7, 0.3, -1.2);
    let p = Vector3::new(0.1, 0.2, 0.3);
    f.tick(Some(&sample(true, p, r_ref)));
    // Turn the device 0.4 rad about the world z axis and move it 0.1 m along world x.
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4);
    f.tick(Some(&sample(
        true,
        p + Vector3::new(0.1, 0.0, 0.0),
        turn * r_ref,
    )));
    let b = *f.offset();
    assert!((b.translation - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12);
    let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
    assert!(b.rotation.angle_to(&expected) < 1e-12);
    // Applied to an action of any orientation, the correction turns it about world z.
    let a = Action::new(
        Pose::new(
            Vector3::new(0.5, 0.0, 0.4),
            UnitQuaternion::from_euler_angles(2.0, -0.5, 0.3),
        ),
        1.0,
    );
    let corr = b.apply(&a);
    let relative = corr.pose.rotation * a.pose.rotation.inverse();
    assert!(relative.angle_to(&expected) < 1e-12);
    assert!((corr.pose.position - a.pose.position - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn offset_decays_to_identity_after_release() {
    let cfg = NudgeFilterConfig {
        tau_s: 0.0,
        decay_tau_s: 0.3,
        ..unlimited()
    };
    let mut f = NudgeFilter::new(cfg);
    let q = UnitQuaternion::identity();
    f.tick(Some(&NudgeSample {
        gripper: Some(0.0),
        ..sample(true, Vector3::zeros(), q)
    }));
    let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3);
    f.tick(Some(&NudgeSample {
        gripper: Some(0.0),
        ..sample(true, Vector3::new(0.0, 0.04, 0.0), turn)
    }));
    assert_eq!(f.offset().gripper, Some(0.0));
    let k = (-cfg.dt() / cfg.decay_tau_s).exp();
    let mut prev = *f.offset();
    let mut ticks = 0;
    while f.mask() {
        f.tick(Some(&sample(false, Vector3::new(0.0, 0.04, 0.0), turn)));
        let b = *f.offset();
        assert_eq!(
            b.gripper, None,
            "the gripper override ends with the release"
        );
        if f.mask() {
            assert!((b.translation - prev.translation * k).norm() < 1e-12);
            assert!((b.angle() - prev.angle() * k).abs() < 1e-9);
        }
        prev = b;
        ticks += 1;
        assert!(ticks < 1000, "never reached the identity");
    }
    assert_eq!(*f.offset(), shm_types::Offset::identity());
    assert!(!f.is_active());
}

#[test]
fn stale_device_counts_as_released() {
    let cfg = NudgeFilterConfig {
        tau_s: 0.0,
        ..unlimited()
    };
    let mut f = NudgeFilter::new(cfg);
    let q = UnitQuaternion::identity();
    let mut now = 0u64;
    let press = NudgeSample {
        received_ns: 0,
        ..sample(true, Vector3::zeros(), q)
    };
    f.update(now, Some(&press));
    let moved = NudgeSample {
        received_ns: 0,
        ..sample(true, Vector3::new(0.05, 0.0, 0.0), q)
    };
    // 15 Hz ticks run inside 125 Hz cycles: one second of cycles gives 15 ticks.
    for _ in 0..125 {
        now += 8_000_000;
        f.update(now, Some(&moved));
    }
    assert!((15..=16).contains(&f.ticks), "ticks {}", f.ticks);
    assert!(
        !f.is_active(),
        "a sample older than stale_after_s releases the button"
    );
    assert!(f.offset().translation.x < 0.05);
}

#[test]
fn an_infinite_displacement_never_makes_the_offset_nan() {
    // Two finite device positions whose difference is infinite (the packet codec bounds
    // positions; the filter must hold on its own): the offset stays finite and bounded, and
    // the dropped step is counted.
    let cfg = unlimited();
    let mut f = NudgeFilter::new(cfg);
    let q = UnitQuaternion::identity();
    f.tick(Some(&sample(true, Vector3::new(-1e308, 0.0, 0.0), q)));
    f.tick(Some(&sample(true, Vector3::new(1e308, 0.0, 0.0), q)));
    f.tick(Some(&sample(true, Vector3::new(1e308, 0.0, 0.0), q)));
    let b = f.offset();
    assert!(
        b.translation.iter().all(|v| v.is_finite())
            && b.rotation.coords.iter().all(|v| v.is_finite()),
        "offset {b:?}"
    );
    assert!(b.translation.norm() <= cfg.max_translation + 1e-12);
    // Released: it decays back to the identity, as after any press.
    for _ in 0..200 {
        f.tick(None);
    }
    assert!(!f.mask(), "offset {:?} after the release", f.offset());
}

fn arb_pose() -> impl Strategy<Value = (Vector3<f64>, UnitQuaternion<f64>)> {
    (
        -0.5..0.5f64,
        -0.5..0.5f64,
        -0.5..0.5f64,
        -3.0..3.0f64,
        -1.5..1.5f64,
        -3.0..3.0f64,
    )
        .prop_map(|(x, y, z, r, p, w)| {
            (
                Vector3::new(x, y, z),
                UnitQuaternion::from_euler_angles(r, p, w),
            )
        })
}

proptest! {
    // A fixed seed: every run checks the same cases, and a failure reproduces.
    #![proptest_config(ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x4e55_4447),
        ..ProptestConfig::default()
    })]
    #[test]
    fn slew_limit_and_bound_are_never_exceeded(
        poses in proptest::collection::vec((arb_pose(), any::<bool>()), 1..60),
        gamma in 0.1..5.0f64,
    ) {
        let cfg = NudgeFilterConfig { gamma, ..NudgeFilterConfig::default() };
        let mut f = NudgeFilter::new(cfg);
        let max_dt = cfg.max_translation_rate * cfg.dt();
        let max_dr = cfg.max_rotation_rate * cfg.dt();
        for ((p, q), held) in poses {
            let before = *f.offset();
            f.tick(Some(&sample(held, p, q)));
            let b = *f.offset();
            prop_assert!((b.translation - before.translation).norm() <= max_dt + 1e-12);
            prop_assert!(b.rotation.angle_to(&before.rotation) <= max_dr + 1e-9);
            prop_assert!(b.translation.norm() <= cfg.max_translation + 1e-12);
            prop_assert!(b.angle() <= cfg.max_rotation + 1e-9);
            prop_assert!(b.is_finite());
        }
    }
}
