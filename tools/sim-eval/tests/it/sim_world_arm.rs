//! The world's arm is the UR10 controller physics: it starts at rest exactly at the home pose,
//! tracks a servo command with the controller's lag, and a command that would need a joint
//! faster than its limit trips a protective stop, reported by the world, after which the arm
//! brakes to rest and ignores commands.

use shm_types::action::Action;
use sim_eval::sim_world::{SimWorld, WorldConfig};
use tabletop::expert::home_pose;
use tabletop::task::{Placement, TaskGeometry, TaskKind};
use ur_sim::arm::Fault;

fn world() -> SimWorld {
    let mut cfg = WorldConfig::new(
        TaskGeometry::paper(TaskKind::PickPlace),
        Placement::at(0.0, -0.7),
        1,
    );
    cfg.camera_on = false;
    SimWorld::new(cfg)
}

#[test]
fn starts_at_home_and_tracks_with_the_servo_lag() {
    let mut w = world();
    let home = home_pose();
    assert!((w.arm().tcp().position - home.position).norm() < 1e-9);
    assert!((w.arm().tcp().rotation.inverse() * home.rotation).angle() < 1e-9);
    assert_eq!(w.arm().gripper(), 1.0);
    // A 0.1 m/s ramp along x for 1 s: the arm follows with a lag of a few cm·s⁻¹ × 33 ms.
    let mut target = home;
    for _ in 0..125 {
        target.position.x += 0.1 * 0.008;
        let s = w.step(&Action::new(target, 0.0));
        assert!(s.fault.is_none());
    }
    let lag = target.position.x - w.arm().tcp().position.x;
    assert!(lag > 0.001 && lag < 0.01, "lag {lag}");
    // The gripper closes at its stroke rate (1.6 strokes/s): closed within the second.
    assert!(w.arm().gripper() < 0.05, "{}", w.arm().gripper());
    for _ in 0..125 {
        w.step(&Action::new(target, 0.0));
    }
    assert!((w.arm().tcp().position - target.position).norm() < 1e-4);
}

#[test]
fn a_jump_trips_a_protective_stop_and_the_arm_stays_stopped() {
    let mut w = world();
    let mut jump = home_pose();
    jump.position.z -= 0.1; // 10 cm in 8 ms
    let s = w.step(&Action::new(jump, 1.0));
    assert!(
        matches!(s.fault, Some(Fault::JointSpeedLimit { .. })),
        "{s:?}"
    );
    assert!(w.arm().fault().is_some());
    for _ in 0..100 {
        assert!(w.step(&Action::new(jump, 1.0)).fault.is_none());
    }
    assert!(!w.arm().physics().moving());
    assert!((w.arm().tcp().position - home_pose().position).norm() < 0.01);
}
