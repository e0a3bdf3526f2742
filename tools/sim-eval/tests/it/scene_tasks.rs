//! The four tasks: the expert succeeds over the evaluation grid, a grasp offset beyond the
//! clearance fails, collisions knock objects, and success is judged by the rules.

use nalgebra::Vector3;
use shm_types::pose::Pose;
use sim_eval::sim_world::{WorldConfig, run_expert};
use tabletop::expert::{Style, top_down};
use tabletop::task::{Placement, TaskGeometry, TaskKind, grid_placements};
use tabletop::{Scene, contact};

fn world(kind: TaskKind, p: Placement, seed: u64) -> WorldConfig {
    let mut cfg = WorldConfig::new(TaskGeometry::paper(kind), p, seed);
    cfg.camera_on = false;
    cfg
}

/// Clearance per side between the open pads and the object along the closing axis, m.
fn clearance(kind: TaskKind) -> f64 {
    let g = TaskGeometry::paper(kind);
    let w = match kind {
        TaskKind::PickPlace => g.cube,
        TaskKind::Pouring | TaskKind::CupUpright => 2.0 * g.cup_radius,
        TaskKind::Insertion => 2.0 * g.part_radius,
    };
    (g.open_width - w) / 2.0
}

#[test]
fn expert_succeeds_on_the_whole_grid_for_every_task() {
    for kind in TaskKind::ALL {
        for (i, p) in grid_placements().into_iter().enumerate() {
            assert!(p.in_workspace());
            let run = run_expert(world(kind, p, 1000 + i as u64), None, None).unwrap();
            assert!(
                run.judgement.success,
                "{} grid {i} at {:?}: {} ({:?}, {:?})",
                kind.name(),
                p.xy,
                run.judgement.reason,
                run.events,
                run.style
            );
        }
    }
}

#[test]
fn expert_varies_from_run_to_run() {
    let p = Placement::at(0.0, -0.7);
    let a = run_expert(world(TaskKind::PickPlace, p, 1), None, None).unwrap();
    let b = run_expert(world(TaskKind::PickPlace, p, 2), None, None).unwrap();
    assert_ne!(a.duration_ns, b.duration_ns);
    assert_ne!(a.path, b.path);
    assert!(a.judgement.success && b.judgement.success);
}

#[test]
fn grasp_offset_beyond_the_clearance_fails_and_within_it_holds() {
    for kind in TaskKind::ALL {
        let p = Placement::at(0.02, -0.68);
        let c = clearance(kind);
        let mut off = Style::nominal();
        off.grasp_error = [c + 0.002, 0.0];
        let run = run_expert(world(kind, p, 5), Some(off), None).unwrap();
        assert!(
            !run.judgement.success,
            "{}: offset {} m succeeded",
            kind.name(),
            c + 0.002
        );
        assert!(
            run.events.knock_steps > 0,
            "{}: the finger did not hit the object",
            kind.name()
        );
        let mut within = Style::nominal();
        within.grasp_error = [c - 0.002, 0.0];
        let run = run_expert(world(kind, p, 5), Some(within), None).unwrap();
        assert!(
            run.judgement.success,
            "{}: within clearance: {}",
            kind.name(),
            run.judgement.reason
        );
        assert_eq!(run.events.grasps, 1);
    }
}

#[test]
fn grasp_off_centre_along_the_pads_fails() {
    let p = Placement::at(0.0, -0.7);
    let mut s = Style::nominal();
    s.grasp_error = [0.0, contact::MAX_PAD_OFFSET + 0.004];
    let run = run_expert(world(TaskKind::PickPlace, p, 3), Some(s), None).unwrap();
    assert_eq!(run.events.grasps, 0);
    assert_eq!(
        run.events.last_grasp_failure,
        Some(contact::GraspFailure::OffCentre)
    );
    assert!(!run.judgement.success);
}

/// Sweep the open gripper sideways through where the object stands, `height` above the table.
fn sweep(kind: TaskKind, height: f64) -> Scene {
    let g = TaskGeometry::paper(kind);
    let mut scene = Scene::new(g, Placement::at(0.0, -0.7));
    for k in 0..=200 {
        let x = -0.15 + 0.3 * k as f64 / 200.0;
        let tcp = Pose::new(Vector3::new(x, -0.7, height), top_down(0.0));
        scene.step(&tcp, 1.0, k * 8_000_000);
    }
    scene
}

#[test]
fn collision_knocks_the_object() {
    // The cube is pushed along the sweep, and ends up beyond it.
    let s = sweep(TaskKind::PickPlace, 0.03);
    assert!(s.events().knock_steps > 0);
    assert!(
        s.object().pose.position.x > 0.1,
        "cube at {:?}",
        s.object().pose.position
    );
    assert!(!s.events().tipped);
    // A standing cup hit high up tips over.
    let s = sweep(TaskKind::Pouring, 0.08);
    assert!(s.events().tipped);
    assert!(contact::axis(s.object()).z.abs() < 0.01);
    // Sweeping above everything touches nothing.
    let s = sweep(TaskKind::Pouring, 0.2);
    assert_eq!(s.events().knock_steps, 0);
    assert_eq!(s.object().pose.position, Vector3::new(0.0, -0.7, 0.0));
}

#[test]
fn approach_onto_the_object_knocks_it() {
    // Descending with a finger straight onto the cube's top pushes it aside.
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let mut scene = Scene::new(g, Placement::at(0.0, -0.7));
    let x = g.open_width / 2.0; // a finger's centre line over the cube's edge region
    for k in 0..=100 {
        let z = 0.15 - 0.13 * k as f64 / 100.0;
        let tcp = Pose::new(Vector3::new(x - 0.012, -0.7, z), top_down(0.0));
        scene.step(&tcp, 1.0, k * 8_000_000);
    }
    assert!(scene.events().knock_steps > 0);
    assert!((scene.object().pose.position.x).abs() > 0.005);
}

fn place_error(kind: TaskKind, err: [f64; 2]) -> sim_eval::sim_world::DemoRun {
    let mut s = Style::nominal();
    s.place_error = err;
    run_expert(world(kind, Placement::at(0.0, -0.7), 9), Some(s), None).unwrap()
}

#[test]
fn success_and_failure_are_judged_by_geometry() {
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    // Released over the box wall: it rests on the rim, not in the box.
    let run = place_error(TaskKind::PickPlace, [-(g.box_inner / 2.0 + 0.004), 0.0]);
    assert!(!run.judgement.success, "{}", run.judgement.reason);
    assert_eq!(run.judgement.reason, "cube not in the box");
    // Well inside the walls: placed.
    assert!(
        place_error(TaskKind::PickPlace, [0.01, -0.01])
            .judgement
            .success
    );

    // Insertion: off the bore by more than the 2.5 mm radial clearance fails, within it succeeds.
    let run = place_error(TaskKind::Insertion, [0.004, 0.0]);
    assert!(!run.judgement.success);
    assert!(
        run.events.strips > 0,
        "the part did not hit the housing: {:?}",
        run.events
    );
    assert!(
        place_error(TaskKind::Insertion, [0.0015, 0.0])
            .judgement
            .success
    );

    // Uprighting: off the marked spot fails.
    let run = place_error(TaskKind::CupUpright, [0.0, 0.03]);
    assert_eq!(run.judgement.reason, "cup upright but off the spot");
    assert!(
        place_error(TaskKind::CupUpright, [0.01, 0.0])
            .judgement
            .success
    );

    // Pouring: a lip outside the target cup does not pour.
    let run = place_error(TaskKind::Pouring, [-0.08, 0.0]);
    assert!(!run.judgement.success);
    assert_eq!(run.events.poured_ns, 0);
}

#[test]
fn short_cup_breaks_the_tall_cup_grasp() {
    // The pouring task's out-of-distribution case: a grasp planned for the tall cup on the
    // short one is too shallow (or misses), so the pour fails.
    let tall = TaskGeometry::paper(TaskKind::Pouring);
    let short = tall.with_short_cup();
    let mut s = Style::nominal();
    s.depth = 0.034 - (tall.cup_height - short.cup_height) + 0.004; // tall-cup grasp height
    let mut cfg = WorldConfig::new(short, Placement::at(0.0, -0.7), 4);
    cfg.camera_on = false;
    let run = run_expert(cfg, Some(s), None).unwrap();
    assert!(!run.judgement.success);
    assert_eq!(run.events.grasps, 0);
    // The expert that sees the short cup succeeds.
    let run = run_expert(cfg, None, None).unwrap();
    assert!(run.judgement.success, "{}", run.judgement.reason);
}

#[test]
fn out_of_distribution_placements_lie_3_to_5_cm_outside() {
    use rand::SeedableRng;
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    for _ in 0..100 {
        let p = tabletop::task::ood_placement(&mut rng);
        assert!(!p.in_workspace());
        let dx = (p.xy.x - tabletop::task::WORKSPACE_CENTRE[0]).abs() - 0.075;
        let dy = (p.xy.y - tabletop::task::WORKSPACE_CENTRE[1]).abs() - 0.10;
        let out = dx.max(dy);
        assert!((0.03 - 1e-9..=0.05 + 1e-9).contains(&out), "{out}");
    }
}
