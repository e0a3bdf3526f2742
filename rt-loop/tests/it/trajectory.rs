//! The trajectory generator: references as the core produces them (10 Hz knots joined by
//! straight lines, steps, ramps, garbage) become commands within the envelope's limits that the
//! envelope never has to cut, and that stay close to the reference.

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use rt_loop::envelope::{Envelope, EnvelopeConfig};
use rt_loop::trajectory::{Trajectory, TrajectoryConfig};
use shm_types::Pose;
use shm_types::dims::CONTROL_PERIOD_NS;
use shm_types::interpolation::interpolate_pose;
use shm_types::pose::rotation_to_vector;

const DT: f64 = CONTROL_PERIOD_NS as f64 * 1e-9;

/// What a run of the generator and the envelope behind it did.
struct Run {
    commands: Vec<Pose>,
    max_deviation: f64,
    envelope_clamps: u64,
    generator: Trajectory,
}

fn run(references: &[Pose]) -> Run {
    let cfg = EnvelopeConfig::default();
    let mut generator = Trajectory::new(TrajectoryConfig::default(), &cfg, references[0]);
    let mut envelope = Envelope::new(cfg, references[0]);
    let mut commands = Vec::with_capacity(references.len());
    let mut max_deviation = 0.0f64;
    for r in references {
        let shaped = generator.next(r, DT);
        let c = envelope.limit(&shaped, DT);
        // The envelope recomposes the rotation: equal up to round-off.
        assert!(
            (c.position - shaped.position).norm() < 1e-12
                && c.rotation.angle_to(&shaped.rotation) < 1e-9,
            "the envelope changed a generated command: {shaped:?} → {c:?}"
        );
        max_deviation = max_deviation.max((c.position - r.position).norm());
        commands.push(c);
    }
    Run {
        commands,
        max_deviation,
        envelope_clamps: envelope.clamps,
        generator,
    }
}

/// Largest speed, acceleration, angular speed and angular acceleration of a command sequence.
fn extremes(c: &[Pose]) -> [f64; 4] {
    let mut out = [0.0f64; 4];
    let v: Vec<Vector3<f64>> = c
        .windows(2)
        .map(|w| (w[1].position - w[0].position) / DT)
        .collect();
    let wv: Vec<Vector3<f64>> = c
        .windows(2)
        .map(|w| rotation_to_vector(&(w[1].rotation * w[0].rotation.inverse())) / DT)
        .collect();
    for x in &v {
        out[0] = out[0].max(x.norm());
    }
    for x in v.windows(2) {
        out[1] = out[1].max((x[1] - x[0]).norm() / DT);
    }
    for x in &wv {
        out[2] = out[2].max(x.norm());
    }
    for x in wv.windows(2) {
        out[3] = out[3].max((x[1] - x[0]).norm() / DT);
    }
    out
}

fn assert_within_limits(c: &[Pose]) {
    let e = EnvelopeConfig::default();
    let f = TrajectoryConfig::default().limit_fraction * (1.0 + 1e-9);
    let [v, a, w, alpha] = extremes(c);
    assert!(v <= f * e.max_speed, "speed {v}");
    assert!(a <= f * e.max_acceleration, "acceleration {a}");
    assert!(w <= f * e.max_angular_speed, "angular speed {w}");
    assert!(
        alpha <= f * e.max_angular_acceleration,
        "angular acceleration {alpha}"
    );
}

/// The 125 Hz reference through 10 Hz knots, straight lines (slerp) between them.
fn through_knots(knots: &[Pose]) -> Vec<Pose> {
    let per = 100_000_000 / CONTROL_PERIOD_NS as usize; // cycles per knot (12.5 → 12)
    let mut out = Vec::new();
    for w in knots.windows(2) {
        for k in 0..per {
            out.push(interpolate_pose(&w[0], &w[1], k as f64 / per as f64));
        }
    }
    out.push(*knots.last().unwrap());
    out
}

fn start() -> Pose {
    Pose::new(
        Vector3::new(0.2, 0.0, 0.5),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3),
    )
}

/// Knots of a wandering path from rest: each 10 Hz segment's velocity differs from the last
/// by up to `dv` m/s (and `dw` rad/s about z), speed capped at `v_max` — a policy's chunk, whose
/// velocity jumps at every knot.
fn wandering(draws: &[(f64, f64, f64, f64)], dv: f64, dw: f64, v_max: f64) -> Vec<Pose> {
    let mut p = start();
    let mut knots = vec![p];
    let (mut v, mut w) = (Vector3::zeros(), 0.0f64);
    for &(x, y, z, r) in draws {
        // Mostly level, as a manipulation path: the path stays well inside the box.
        let d = Vector3::new(x, y, 0.25 * z);
        let d = if d.norm() > 1.0 { d / d.norm() } else { d };
        v += d * dv;
        if v.norm() > v_max {
            v *= v_max / v.norm();
        }
        w = (w + r * dw).clamp(-0.5, 0.5);
        p = Pose::new(
            p.position + v * 0.1,
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, w * 0.1)) * p.rotation,
        );
        knots.push(p);
    }
    knots
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5452_414a),
        ..ProptestConfig::default()
    })]

    /// Paths up to 20 cm/s and 0.5 rad/s whose velocity jumps by up to 5 cm/s and 0.2 rad/s
    /// at every 10 Hz knot: the envelope never fires, the limits hold, and the command stays
    /// within 5 mm of the reference.
    #[test]
    fn knot_paths_are_followed_within_limits_and_5_mm(
        draws in proptest::collection::vec(
            (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 20..40)
    ) {
        let reference = through_knots(&wandering(&draws, 0.05, 0.2, 0.2));
        let r = run(&reference);
        prop_assert_eq!(r.envelope_clamps, 0);
        assert_within_limits(&r.commands);
        prop_assert!(r.max_deviation < 5e-3, "deviation {} m", r.max_deviation);
    }
}

#[test]
fn a_constant_velocity_reference_is_followed_exactly() {
    let v = Vector3::new(0.1, -0.05, 0.02);
    let reference: Vec<Pose> = (0..500)
        .map(|k| {
            let mut p = start();
            p.position += v * (k as f64 * DT).max(0.0);
            p
        })
        .collect();
    let r = run(&reference);
    assert_eq!(r.envelope_clamps, 0);
    assert_within_limits(&r.commands);
    let late = r.commands[300..]
        .iter()
        .zip(&reference[300..])
        .map(|(c, p)| (c.position - p.position).norm())
        .fold(0.0, f64::max);
    assert!(late < 1e-6, "steady-state error {late} m");
}

#[test]
fn a_step_is_reached_without_overshoot_within_the_limits() {
    let mut target = start();
    target.position.x += 0.10;
    target.rotation =
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3, 0.0)) * target.rotation;
    let mut reference = vec![start()];
    reference.extend(std::iter::repeat_n(target, 3 * 125));
    let r = run(&reference);
    assert_eq!(r.envelope_clamps, 0);
    assert_within_limits(&r.commands);
    let x0 = start().position.x;
    let overshoot = r
        .commands
        .iter()
        .map(|c| c.position.x - (x0 + 0.10))
        .fold(f64::MIN, f64::max);
    assert!(overshoot < 1e-4, "overshoot {overshoot} m");
    let last = r.commands.last().unwrap();
    assert!((last.position - target.position).norm() < 1e-5);
    assert!(last.rotation.angle_to(&target.rotation) < 1e-5);
    assert!(r.generator.limited > 0, "a 10 cm step needs the limits");
}

#[test]
fn garbage_references_decelerate_to_a_stop_inside_the_box() {
    let mut moving: Vec<Pose> = (0..200)
        .map(|k| {
            let mut p = start();
            p.position.y += 0.15 * k as f64 * DT;
            p
        })
        .collect();
    let nan = Pose::new(Vector3::new(f64::NAN, 0.0, 0.0), start().rotation);
    let far = Pose::new(Vector3::new(1e300, -1e300, 1e300), start().rotation);
    moving.extend(std::iter::repeat_n(nan, 100));
    moving.extend(std::iter::repeat_n(far, 400));
    let r = run(&moving);
    assert_within_limits(&r.commands);
    assert!(r.commands.iter().all(|c| c.is_finite()));
    let box_ok = |c: &Pose| EnvelopeConfig::default().contains(&c.position);
    assert!(r.commands.iter().all(box_ok));
    assert_eq!(r.generator.refused, 100);
    assert_eq!(r.generator.outside_box, 400);
    // Under the NaNs the command comes to rest at the last finite reference.
    let v = (r.commands[299].position - r.commands[298].position).norm() / DT;
    assert!(v < 1e-4, "still moving at {v} m/s");
    assert!((r.commands[299].position - moving[199].position).norm() < 1e-4);
}
