//! The scripted teacher: it presses only when the robot heads for a near-miss, moves its hand
//! towards the true error after a reaction delay, and speaks the nudge packet.

use nalgebra::Vector3;
use sim_eval::sim_world::{SimWorld, WorldConfig};
use tabletop::expert::{Style, home_pose, plan};
use tabletop::task::{Placement, TaskGeometry, TaskKind};
use tabletop::teacher::{NUDGE_PACKET_LEN, Teacher, TeacherConfig};

struct Watched {
    presses: u32,
    first_press_ns: Option<u64>,
    first_error_ns: Option<u64>,
    hand_at_press: Option<Vector3<f64>>,
    hand_max: Vector3<f64>,
    packets: Vec<[u8; NUDGE_PACKET_LEN]>,
}

/// Run the expert with a grasp error and watch it with a teacher (the teacher's output is
/// only observed here, not applied).
fn watch(kind: TaskKind, grasp_error: [f64; 2]) -> Watched {
    watch_with(kind, grasp_error, TeacherConfig::default())
}

/// [`watch`] with a teacher configured as `cfg`.
fn watch_with(kind: TaskKind, grasp_error: [f64; 2], teacher_cfg: TeacherConfig) -> Watched {
    let g = TaskGeometry::paper(kind);
    let p = Placement::at(0.0, -0.7);
    let mut cfg = WorldConfig::new(g, p, 11);
    cfg.camera_on = false;
    let mut s = Style::nominal();
    s.grasp_error = grasp_error;
    let traj = plan(&g, &p, &home_pose(), &s);
    let mut world = SimWorld::new(cfg);
    let mut teacher = Teacher::new(teacher_cfg, 3);
    let mut w = Watched {
        presses: 0,
        first_press_ns: None,
        first_error_ns: None,
        hand_at_press: None,
        hand_max: Vector3::zeros(),
        packets: Vec::new(),
    };
    let mut rest = None;
    while (world.now_ns() as f64) < traj.duration() * 1e9 {
        let cmd = traj.sample((world.now_ns() + 8_000_000) as f64 * 1e-9);
        world.step(&cmd);
        let radius = teacher_cfg.watch_radius;
        if let Some(seen) = tabletop::teacher::near_miss(world.scene(), radius)
            && seen.error.norm() > seen.tolerance
            && w.first_error_ns.is_none()
        {
            w.first_error_ns = Some(world.now_ns());
        }
        if let Some(sample) = teacher.step(world.now_ns(), world.scene()) {
            rest.get_or_insert(sample.position);
            if sample.button {
                if w.first_press_ns.is_none() {
                    w.first_press_ns = Some(world.now_ns());
                    w.hand_at_press = Some(sample.position);
                }
                let d = sample.position - w.hand_at_press.unwrap();
                if d.norm() > w.hand_max.norm() {
                    w.hand_max = d;
                }
            }
            w.packets.push(sample.to_packet());
        }
    }
    w.presses = teacher.presses();
    w
}

#[test]
fn no_near_miss_no_press() {
    let w = watch(TaskKind::PickPlace, [0.0, 0.0]);
    assert_eq!(w.presses, 0);
    assert!(w.packets.len() > 100, "the device streams while idle");
    assert!(w.packets.iter().all(|p| p[6] & 1 == 0));
}

#[test]
fn near_miss_gets_a_delayed_press_towards_the_true_error() {
    // The robot aims 4 mm off along the closing axis (−x in the base frame for a top-down
    // grasp with zero yaw: tool x = world x), past half the 5 mm clearance.
    let w = watch(TaskKind::Insertion, [0.004, 0.0]);
    assert!(w.presses >= 1);
    let (seen, pressed) = (w.first_error_ns.unwrap(), w.first_press_ns.unwrap());
    let delay = (pressed - seen) as f64 * 1e-9;
    assert!((0.29..0.4).contains(&delay), "reaction {delay} s");
    // The object is at −x of the TCP, so the hand moves towards −x, mostly horizontally.
    assert!(w.hand_max.x < -0.001, "hand moved {:?}", w.hand_max);
    assert!(w.hand_max.x.abs() > 2.0 * w.hand_max.y.abs());
    // Packets: magic, version 1, button flag, increasing sequence.
    let mut last_seq = 0;
    let mut held = 0;
    for p in &w.packets {
        assert_eq!(&p[0..4], b"FCNG");
        assert_eq!(u16::from_le_bytes([p[4], p[5]]), 1);
        let seq = u32::from_le_bytes([p[8], p[9], p[10], p[11]]);
        assert!(seq > last_seq);
        last_seq = seq;
        held += usize::from(p[6] & 1 == 1);
        let w0 = f64::from_le_bytes(p[44..52].try_into().unwrap());
        let q: Vec<f64> = (0..4)
            .map(|k| f64::from_le_bytes(p[44 + 8 * k..52 + 8 * k].try_into().unwrap()))
            .collect();
        assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-9 && w0 > 0.99);
    }
    assert!(
        held > 5 && held < w.packets.len(),
        "button held in {held} packets"
    );
    // It lets go again: the last packets have the button released.
    assert_eq!(w.packets.last().unwrap()[6] & 1, 0);
}

#[test]
fn while_the_grasp_is_off_the_trigger_holds_the_gripper_open_and_only_then() {
    // 4 mm off along the closing axis of the insertion part (5 mm clearance): the teacher
    // holds the button and works the trigger (flags bit 1, the value at bytes 76..84); with
    // the button released it sends no gripper command.
    let trigger = TeacherConfig {
        use_trigger: true,
        ..TeacherConfig::default()
    };
    let w = watch_with(TaskKind::Insertion, [0.004, 0.0], trigger);
    let gripper = |p: &[u8; NUDGE_PACKET_LEN]| {
        (p[6] & 2 == 2).then(|| f64::from_le_bytes(p[76..84].try_into().unwrap()))
    };
    // The first press (the grasp's): it begins with the gripper held open; the trigger
    // closes it only once the teacher sees the gripper over the object, and for good.
    let first: Vec<Option<f64>> = w
        .packets
        .iter()
        .skip_while(|p| p[6] & 1 == 0)
        .take_while(|p| p[6] & 1 == 1)
        .map(gripper)
        .collect();
    assert!(first.len() > 5, "{} packets", first.len());
    assert!(first[..5].iter().all(|g| *g == Some(1.0)), "{first:?}");
    let closed_at = first
        .iter()
        .position(|g| *g == Some(0.0))
        .unwrap_or(first.len());
    assert!(
        first[..closed_at].iter().all(|g| *g == Some(1.0)),
        "{first:?}"
    );
    assert!(
        first[closed_at..].iter().all(|g| *g == Some(0.0)),
        "{first:?}"
    );
    assert!(
        w.packets
            .iter()
            .filter(|p| p[6] & 1 == 0)
            .all(|p| gripper(p).is_none()),
        "no gripper command without the button"
    );
    // Without the trigger (the default), a press commands no gripper either.
    let w = watch(TaskKind::Insertion, [0.004, 0.0]);
    assert!(w.presses >= 1);
    assert!(w.packets.iter().all(|p| gripper(p).is_none()));
}
