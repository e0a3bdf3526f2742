//! Closed-loop rollouts through rt-loop's control core in the simulated-clock world: the
//! expert as a chunk source succeeds; an expert that aims off fails, and the scripted
//! teacher's nudge packets, through the intake and the core's nudge filter, rescue it; the
//! recorded episode carries what the trainer joins; the same seed gives the same episode.

use shm_types::dims::H_PRED;
use shm_types::episode::{Episode, EpisodeKind, Outcome};
use sim_eval::evaluation::recording::record_rollout;
use sim_eval::evaluation::{ExpertChunkSource, RolloutConfig, run_rollout};
use sim_eval::sim_world::WorldConfig;
use tabletop::expert::{Pace, Style};
use tabletop::task::{Placement, TaskGeometry, TaskKind};
use tabletop::teacher::{Teacher, TeacherConfig};

fn setup(grasp_error: [f64; 2], seed: u64) -> (RolloutConfig, ExpertChunkSource) {
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let p = Placement::at(0.02, -0.72);
    let mut style = Style::nominal();
    style.grasp_error = grasp_error;
    let cfg = RolloutConfig::new(WorldConfig::new(g, p, seed));
    (cfg, ExpertChunkSource::new(&g, &p, &style))
}

#[test]
fn expert_chunks_through_the_core_succeed() {
    let (mut cfg, mut src) = setup([0.0, 0.0], 3);
    cfg.world.camera_on = false;
    let r = run_rollout(&cfg, &mut src, None, None).unwrap();
    assert!(r.success(), "{r:?}");
    assert!(r.chunks >= 5, "{r:?}");
    assert_eq!(r.source_errors, 0);
    assert_eq!(r.corrected_steps, 0);
    assert!(!r.protective_stop);
    assert!(r.stop_reason.is_none(), "{r:?}");
    // The expert's chunks are within the envelope's limits: the generator follows them
    // and the envelope never cuts.
    assert_eq!(r.command.clamped_cycles, 0, "{r:?}");
}

#[test]
fn the_teacher_rescues_an_off_aim_grasp_through_the_nudge_path() {
    // 16 mm off along the pads: the grasp closes off the cube's centre and fails.
    let (mut cfg, mut src) = setup([0.0, 0.016], 5);
    cfg.world.camera_on = false;
    let base = run_rollout(&cfg, &mut src, None, None).unwrap();
    assert!(!base.success(), "uncorrected should fail: {base:?}");
    let mut teacher = Teacher::new(TeacherConfig::default(), 7);
    let fixed = run_rollout(&cfg, &mut src, Some(&mut teacher), None).unwrap();
    assert!(fixed.presses >= 1, "{fixed:?}");
    assert!(fixed.corrected_steps > 0, "{fixed:?}");
    assert!(fixed.success(), "corrected should succeed: {fixed:?}");
    // The nudges move the target smoothly enough that the envelope (almost) never cuts.
    assert!(
        fixed.command.clamped_cycles * 100 < fixed.command.servo_cycles,
        "{fixed:?}"
    );
}

#[test]
fn a_corrected_rollout_records_what_the_trainer_joins_and_repeats_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let run = |name: &str| {
        let (cfg, mut src) = setup([0.0, 0.016], 5);
        let path = dir.join(name);
        let (r, file) = record_rollout(
            &cfg,
            &mut src,
            Some(TeacherConfig::default()),
            &path,
            0,
            0,
            &[],
        )
        .unwrap();
        (
            r,
            Episode::read(&file).unwrap(),
            std::fs::read(&file).unwrap(),
        )
    };
    let (r, ep, bytes) = run("a.mcap");
    let (r2, _, bytes2) = run("b.mcap");
    assert_eq!(r, r2);
    assert!(bytes == bytes2, "same seed, same episode file");
    assert_eq!(ep.meta.kind, EpisodeKind::CorrectedRollout);
    assert_eq!(
        ep.meta.outcome,
        Some(if r.success() {
            Outcome::Success
        } else {
            Outcome::Failure
        })
    );
    // Observations at 10 Hz over the episode, with points.
    let secs = r.duration_ns as f64 * 1e-9;
    assert!((ep.observations.len() as f64 - secs * 10.0).abs() <= 2.0);
    assert!(ep.observations.iter().all(|o| !o.points.is_empty()));
    // Chunks with H rows; every step names a recorded chunk and a row that was due then.
    assert_eq!(ep.chunks.len(), r.chunks as usize);
    assert!(
        ep.chunks
            .iter()
            .all(|c| c.x0.len() == H_PRED && c.a_base.len() == H_PRED)
    );
    assert_eq!(ep.steps.len(), r.steps as usize);
    for s in &ep.steps {
        let c = ep
            .chunks
            .iter()
            .find(|c| c.seq == s.chunk_seq)
            .expect("chunk");
        let due = c.start_stamp_ns + u64::from(s.index_in_chunk) * 100_000_000;
        assert!(
            s.stamp_ns.abs_diff(due) <= 8_000_000,
            "{} vs {due}",
            s.stamp_ns
        );
        assert!(s.a_base.is_some() && s.a_corr.is_some());
    }
    let masked: Vec<_> = ep.steps.iter().filter(|s| s.mask).collect();
    assert_eq!(masked.len(), r.corrected_steps as usize);
    assert!(!masked.is_empty());
    // A corrected step's a_corr differs from its a_base by the offset.
    assert!(masked.iter().any(|s| {
        let (a, b) = (s.a_base.unwrap(), s.a_corr.unwrap());
        (0..3).any(|i| (a[i] - b[i]).abs() > 1e-3)
    }));
}

#[test]
fn every_task_s_robot_paced_expert_is_executed_within_five_millimetres_of_its_path() {
    // Experts paced for the robot plan within its limits, so rt-loop's generator follows their
    // chunks without falling behind: the command stays within 5 mm of the target at every
    // cycle (1.2–1.4 mm here). The same pick-and-place expert at the free pace (moves up to
    // 0.47 m/s against the envelope's 0.25) lags its own plan by 12 cm.
    for kind in [
        TaskKind::PickPlace,
        TaskKind::CupUpright,
        TaskKind::Pouring,
        TaskKind::Insertion,
    ] {
        let g = TaskGeometry::paper(kind);
        let p = Placement::at(0.02, -0.72);
        let mut cfg = RolloutConfig::new(WorldConfig::new(g, p, 3));
        cfg.world.camera_on = false;
        let style = Style {
            pace: Pace::Robot,
            ..Style::nominal()
        };
        let mut src = ExpertChunkSource::new(&g, &p, &style);
        let r = run_rollout(&cfg, &mut src, None, None).unwrap();
        assert!(r.success(), "{kind:?}: {r:?}");
        assert_eq!(r.command.clamped_cycles, 0, "{kind:?}: {r:?}");
        assert!(
            r.command.max_deviation_m <= 0.005,
            "{kind:?}: the command was {:.1} mm from the target",
            r.command.max_deviation_m * 1e3
        );
        if kind == TaskKind::PickPlace {
            let mut free = ExpertChunkSource::new(&g, &p, &Style::nominal());
            let f = run_rollout(&cfg, &mut free, None, None).unwrap();
            assert!(f.command.max_deviation_m > 0.01, "{f:?}");
        }
    }
}

#[test]
fn the_expert_s_limits_are_the_control_loop_s() {
    let envelope = rt_loop::envelope::EnvelopeConfig::default();
    let f = rt_loop::trajectory::TrajectoryConfig::default().limit_fraction;
    let robot = tabletop::trajectory::MotionLimits::ROBOT;
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(robot.speed, envelope.max_speed * f), "{robot:?}");
    assert!(close(
        robot.acceleration,
        envelope.max_acceleration * f / 2.0
    ));
    assert!(close(robot.angular_speed, envelope.max_angular_speed * f));
    assert!(close(
        robot.angular_acceleration,
        envelope.max_angular_acceleration * f / 2.0
    ));
}
