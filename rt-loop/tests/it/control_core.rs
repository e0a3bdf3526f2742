//! The sans-IO core on a simulated clock: chunk streaming, seams, starvation, nudges,
//! watchdogs and the envelope.

use crate::common::{PerfectRobot, ScriptedInference, T0, path};
use nalgebra::{UnitQuaternion, Vector3};
use rt_loop::control_core::{
    Command, ControlCore, CoreConfig, CycleInput, CycleOutput, LoopState, StepSample, StopReason,
};
use rt_loop::nudge_packet::NudgeSample;
use shm_types::dims::{CONTROL_PERIOD_NS, H_EXEC, H_PRED};

struct Run {
    core: ControlCore,
    robot: PerfectRobot,
    inference: ScriptedInference,
    now: u64,
    nudge: Option<NudgeSample>,
    steps: Vec<StepSample>,
    commands: Vec<(u64, Command)>,
}

impl Run {
    fn new(config: CoreConfig, latency_ns: u64) -> Self {
        let robot = PerfectRobot::at(&path(T0), T0);
        let core = ControlCore::new(config, &robot.feedback, T0, 1);
        Self {
            core,
            robot,
            inference: ScriptedInference::new(latency_ns),
            now: T0,
            nudge: None,
            steps: Vec::new(),
            commands: Vec::new(),
        }
    }

    fn cycle(&mut self) -> CycleOutput {
        self.now += CONTROL_PERIOD_NS;
        let chunk = self.inference.poll(self.now);
        let out = self.core.step(&CycleInput {
            now_ns: self.now,
            robot: &self.robot.feedback,
            nudge: self.nudge.as_ref(),
            chunk: chunk.as_ref(),
        });
        if let Some(r) = &out.request {
            self.inference.request(r, self.now);
        }
        self.robot.apply(&out.command, self.now);
        if let Some(s) = out.step {
            self.steps.push(s);
        }
        self.commands.push((self.now, out.command));
        out
    }

    fn servo_positions(&self) -> Vec<(u64, Vector3<f64>)> {
        self.commands
            .iter()
            .filter_map(|(t, c)| match c {
                Command::Servo { pose, .. } => Some((*t, pose.position)),
                _ => None,
            })
            .collect()
    }
}

fn max_step(positions: &[(u64, Vector3<f64>)]) -> f64 {
    positions
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).norm())
        .fold(0.0, f64::max)
}

fn max_accel(positions: &[(u64, Vector3<f64>)]) -> f64 {
    let dt = CONTROL_PERIOD_NS as f64 * 1e-9;
    positions
        .windows(3)
        .map(|w| (w[2].1 - 2.0 * w[1].1 + w[0].1).norm() / (dt * dt))
        .fold(0.0, f64::max)
}

#[test]
fn scripted_chunks_track_the_path_seamlessly() {
    let cfg = CoreConfig::default();
    let mut run = Run::new(cfg, 150_000_000);
    for _ in 0..(125 * 8) {
        let out = run.cycle();
        assert_ne!(
            out.state,
            LoopState::Stopped,
            "stopped: {:?}",
            out.stop_reason
        );
    }
    assert_eq!(run.core.state(), LoopState::Running);
    // After the first chunk has blended in, the command follows the path closely.
    let positions = run.servo_positions();
    let first_chunk = run.core.schedule().accepted;
    assert!(first_chunk >= 7, "chunks accepted: {first_chunk}");
    let mut worst = 0.0f64;
    for (t, p) in positions.iter().filter(|(t, _)| *t > T0 + 1_500_000_000) {
        worst = worst.max((p - path(*t).pose.position).norm());
    }
    assert!(worst < 1e-3, "tracking error {worst} m");
    // No jump anywhere: per-cycle motion stays near the path speed (1.5 cm/s · 8 ms).
    assert!(
        max_step(&positions) < 0.2e-3,
        "largest step {}",
        max_step(&positions)
    );
    // Ten steps recorded per chunk, indices 0..H_EXEC, with the chunk's own action as a_base.
    let per_chunk: Vec<u32> = run
        .steps
        .iter()
        .filter(|s| s.chunk_seq == 3)
        .map(|s| s.index_in_chunk)
        .collect();
    assert_eq!(per_chunk, (0..H_EXEC as u32).collect::<Vec<_>>());
    for s in &run.steps {
        assert!(!s.mask);
        assert_eq!(s.a_base, s.a_corr);
    }
    assert_eq!(run.core.schedule().refused, 0);
    assert_eq!(run.core.schedule().re_requests, 0);
    // Smooth commands: the envelope never cut one; every recorded step carries its cycles
    // (12 or 13 at 125 Hz against 10 Hz, the first one the cycles before it), and together
    // they are every commanding cycle up to the last step.
    assert_eq!(run.core.stats().clamped_cycles, 0);
    assert!(run.core.stats().max_deviation_m < 1e-3);
    for s in &run.steps[1..] {
        assert!(
            (12..=13).contains(&s.control.cycles),
            "{} cycles",
            s.control.cycles
        );
        assert_eq!(s.control.clamped_cycles, 0);
    }
    let recorded: u64 = run.steps.iter().map(|s| u64::from(s.control.cycles)).sum();
    assert!(
        recorded <= run.core.stats().servo_cycles && recorded + 13 >= run.core.stats().servo_cycles
    );
}

#[test]
fn chunks_run_from_their_first_index() {
    // A policy's chunk starts at its oldest observation: rows before `first_index` are the
    // past and are never executed; steps carry the chunk's own row index.
    let mut run = Run::new(CoreConfig::default(), 150_000_000);
    run.inference.first_index = 3;
    for _ in 0..(125 * 6) {
        run.cycle();
    }
    assert_eq!(run.core.state(), LoopState::Running);
    let positions = run.servo_positions();
    let mut worst = 0.0f64;
    for (t, p) in positions.iter().filter(|(t, _)| *t > T0 + 1_500_000_000) {
        worst = worst.max((p - path(*t).pose.position).norm());
    }
    assert!(worst < 1e-3, "tracking error {worst} m");
    // The past rows are 1 m above the path: none was ever commanded.
    assert!(positions.iter().all(|(_, p)| (p.z - 0.35).abs() < 1e-6));
    // With less overlap left after the executed rows, the old chunk holds its last row for
    // the end of the blend: still no jump (the path moves 0.12 mm per cycle).
    assert!(
        max_step(&positions) < 0.3e-3,
        "largest step {}",
        max_step(&positions)
    );
    let rows: Vec<u32> = run
        .steps
        .iter()
        .filter(|s| s.chunk_seq == 3)
        .map(|s| s.index_in_chunk)
        .collect();
    assert_eq!(rows, (3..3 + H_EXEC as u32).collect::<Vec<_>>());
    // A first row that leaves fewer than H_EXEC rows is refused.
    run.inference.first_index = H_PRED - H_EXEC + 1;
    let before = run.core.schedule().refused;
    for _ in 0..125 {
        run.cycle();
    }
    assert!(run.core.schedule().refused > before);
}

#[test]
fn disagreeing_chunks_blend_without_a_jump() {
    let mut run = Run::new(CoreConfig::default(), 120_000_000);
    run.inference.bias_per_chunk = Vector3::new(0.0, 0.0, 0.01); // ±1 cm, alternating
    for _ in 0..(125 * 6) {
        run.cycle();
    }
    let positions = run.servo_positions();
    let env = CoreConfig::default().envelope;
    // A 2 cm disagreement at every seam: the blend and the envelope keep the command within
    // the speed and acceleration limits (a raw switch would step 2 cm in one cycle).
    let dt = CONTROL_PERIOD_NS as f64 * 1e-9;
    assert!(
        max_step(&positions) <= env.max_speed * dt + 1e-9,
        "largest step {}",
        max_step(&positions)
    );
    assert!(max_accel(&positions) <= env.max_acceleration * 1.0001);
    // Between seams the command settles onto the executing chunk.
    let (t, p) = *positions.last().unwrap();
    let c = run.core.schedule().current().unwrap();
    let expect = c.at(t).pose.position;
    assert!((p - expect).norm() < 1e-3, "{p:?} vs {expect:?}");
}

#[test]
fn killed_chunk_source_holds_then_stops_without_a_jump() {
    let cfg = CoreConfig::default();
    let mut run = Run::new(cfg, 100_000_000);
    for _ in 0..(125 * 4) {
        run.cycle();
    }
    run.inference.alive = false;
    let killed_at = run.now;
    let mut saw_holding = false;
    let mut stop_commands = 0;
    for _ in 0..(125 * 4) {
        let out = run.cycle();
        saw_holding |= out.state == LoopState::Holding;
        if out.command == Command::Stop {
            stop_commands += 1;
        }
    }
    assert!(saw_holding);
    assert_eq!(run.core.state(), LoopState::Stopped);
    assert_eq!(run.core.stop_reason(), Some(StopReason::Starved));
    assert_eq!(stop_commands, 1, "the stop is sent once, then nothing");
    assert!(matches!(run.commands.last(), Some((_, Command::Idle))));
    let positions = run.servo_positions();
    assert!(max_step(&positions) < 0.2e-3);
    assert!(max_accel(&positions) <= cfg.envelope.max_acceleration * 1.0001);
    // Holding: the last commands before the stop are (almost) at rest.
    let tail = &positions[positions.len() - 10..];
    assert!(
        max_step(tail) < 1e-6,
        "still moving when stopped: {}",
        max_step(tail)
    );
    let stopped_at = run
        .commands
        .iter()
        .find(|(_, c)| *c == Command::Stop)
        .unwrap()
        .0;
    let latest =
        killed_at + 1_400_000_000 + (cfg.schedule.hold_timeout_s * 1e9) as u64 + 200_000_000;
    assert!(
        stopped_at < latest,
        "stopped {} s after the kill",
        (stopped_at - killed_at) as f64 * 1e-9
    );
}

#[test]
fn a_held_nudge_shifts_the_path_by_the_filtered_offset() {
    let cfg = CoreConfig::default();
    let mut run = Run::new(cfg, 100_000_000);
    for _ in 0..(125 * 2) {
        run.cycle();
    }
    let q = UnitQuaternion::identity();
    let device = Vector3::new(0.2, 0.0, 1.0);
    for i in 0..(125 * 3) {
        let moved = if i == 0 {
            device
        } else {
            device + Vector3::new(0.0, 0.03, 0.0)
        };
        run.nudge = Some(NudgeSample {
            received_ns: run.now,
            button: true,
            position: moved,
            rotation: q,
            gripper: None,
        });
        let out = run.cycle();
        assert!(out.nudge_active || i == 0);
    }
    let b = *run.core.filter().offset();
    assert!(
        (b.translation - Vector3::new(0.0, 0.03, 0.0)).norm() < 1e-4,
        "offset {:?}",
        b.translation
    );
    let (t, p) = *run.servo_positions().last().unwrap();
    let shifted = path(t).pose.position + b.translation;
    assert!(
        (p - shifted).norm() < 1e-3,
        "command {p:?} vs shifted path {shifted:?}"
    );
    let last = run.steps.last().unwrap();
    assert!(last.mask);
    assert!((last.a_corr.pose.position - last.a_base.pose.position - b.translation).norm() < 1e-3);
    // Release: the path returns to the policy's.
    run.nudge = None;
    for _ in 0..(125 * 5) {
        run.cycle();
    }
    assert!(!run.core.filter().mask());
    let (t, p) = *run.servo_positions().last().unwrap();
    assert!((p - path(t).pose.position).norm() < 1e-3);
    // The offset slews at most at the filter's rate; the envelope smooths its onset.
    let ps = run.servo_positions();
    let dt = CONTROL_PERIOD_NS as f64 * 1e-9;
    assert!(
        max_step(&ps) <= cfg.envelope.max_speed * dt + 1e-9,
        "largest step {}",
        max_step(&ps)
    );
    assert!(max_accel(&ps) <= cfg.envelope.max_acceleration * 1.0001);
    // The trajectory generator shaped the onset and the release: the envelope never cut, and
    // the command never strayed more than 5 mm from the corrected target.
    assert_eq!(run.core.stats().clamped_cycles, 0);
    assert_eq!(run.core.envelope().clamps, 0);
    assert!(
        run.core.stats().max_deviation_m < 5e-3,
        "deviation {} m",
        run.core.stats().max_deviation_m
    );
}

#[test]
fn stale_state_and_protective_stop_stop_the_loop() {
    let mut run = Run::new(CoreConfig::default(), 100_000_000);
    for _ in 0..125 {
        run.cycle();
    }
    // The robot stops reporting.
    let frozen = run.robot.feedback;
    let mut out = run.cycle();
    for _ in 0..20 {
        run.now += CONTROL_PERIOD_NS;
        out = run.core.step(&CycleInput {
            now_ns: run.now,
            robot: &frozen,
            nudge: None,
            chunk: None,
        });
    }
    assert_eq!(out.state, LoopState::Stopped);
    assert_eq!(out.stop_reason, Some(StopReason::StaleState));
    assert_eq!(out.command, Command::Idle);

    let mut run = Run::new(CoreConfig::default(), 100_000_000);
    for _ in 0..125 {
        run.cycle();
    }
    run.robot.feedback.safety_mode = 3; // protective stop
    let out = run.cycle();
    assert_eq!(out.state, LoopState::Stopped);
    assert_eq!(
        out.stop_reason,
        Some(StopReason::RobotNotNormal {
            robot_mode: 7,
            safety_mode: 3
        })
    );
    assert_eq!(out.command, Command::Idle);
}

#[test]
fn requested_stop_sends_one_stop() {
    let mut run = Run::new(CoreConfig::default(), 100_000_000);
    for _ in 0..50 {
        run.cycle();
    }
    run.core.request_stop();
    assert_eq!(run.cycle().command, Command::Stop);
    assert_eq!(run.cycle().command, Command::Idle);
    assert_eq!(run.core.stop_reason(), Some(StopReason::Requested));
}

#[test]
fn commands_never_leave_the_workspace_box() {
    let mut cfg = CoreConfig::default();
    // The path's circle reaches x = 0.50 m; cut the box at 0.48 m.
    cfg.envelope.workspace_max[0] = 0.48;
    let mut run = Run::new(cfg, 100_000_000);
    for _ in 0..(125 * 12) {
        run.cycle();
    }
    for (_, p) in run.servo_positions() {
        assert!(p.x <= 0.48 + 1e-12);
    }
    // The generator stops the command at the wall; the cycles whose target lay beyond it
    // count as clamped.
    assert!(run.core.stats().clamped_cycles > 0);
    assert!(run.core.trajectory().outside_box > 0);
}

#[test]
fn starting_outside_the_box_refuses_to_move() {
    let mut cfg = CoreConfig::default();
    cfg.envelope.workspace_min[2] = 0.4; // the start pose is at z = 0.35
    let mut run = Run::new(cfg, 100_000_000);
    let out = run.cycle();
    assert_eq!(out.stop_reason, Some(StopReason::OutsideWorkspace));
    assert_eq!(out.command, Command::Idle);
}

#[test]
fn rows_are_timed_from_the_start_even_near_clock_zero() {
    use rt_loop::chunk_schedule::ActiveChunk;
    use shm_types::Action;
    use shm_types::dims::ACTION_PERIOD_NS as P;
    // A simulated clock starts at 0: the start (250 ms) comes before row 0's time would be.
    let c = ActiveChunk {
        seq: 1,
        start_ns: 250_000_000,
        first: 3,
        actions: [Action::default(); H_PRED],
    };
    assert_eq!(c.index_at(0), 3);
    assert_eq!(c.index_at(250_000_000), 3);
    assert_eq!(c.index_at(250_000_000 + P + 1), 4);
    assert_eq!(c.index_at(250_000_000 + 9 * P), 12);
    assert_eq!(c.end_ns(), 250_000_000 + (H_PRED as u64 - 4) * P);
    assert_eq!(c.index_at(c.end_ns() + 5 * P), H_PRED - 1);
}

#[test]
fn a_non_finite_offset_becomes_no_correction_at_the_envelope() {
    use rt_loop::envelope::Envelope;
    use shm_types::{Offset, Pose};
    let mut env = Envelope::new(CoreConfig::default().envelope, Pose::identity());
    for bad in [
        Offset {
            translation: Vector3::new(f64::NAN, 0.0, 0.0),
            ..Offset::identity()
        },
        Offset {
            translation: Vector3::new(f64::INFINITY, 0.0, 0.0),
            ..Offset::identity()
        },
        Offset {
            rotation: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                f64::NAN,
                0.0,
                0.0,
                0.0,
            )),
            ..Offset::identity()
        },
        Offset {
            gripper: Some(f64::NAN),
            ..Offset::identity()
        },
    ] {
        let mut b = bad;
        assert!(env.clamp_offset(&mut b), "{bad:?} passed");
        assert_eq!(b, Offset::identity(), "{bad:?}");
    }
    assert_eq!(env.clamps, 4);
    let mut fine = Offset {
        translation: Vector3::new(0.01, 0.0, 0.0),
        ..Offset::identity()
    };
    assert!(!env.clamp_offset(&mut fine));
}

#[test]
fn a_warmed_core_steps_exactly_as_an_unwarmed_one() {
    // Two cores over the same robot, chunks and nudges; one is warmed before every cycle (as
    // the loop does 0.2 ms before a cycle is due), with the cycle's time and the last inputs.
    let mut warmed_robot = PerfectRobot::at(&path(T0), T0);
    let mut plain_robot = PerfectRobot::at(&path(T0), T0);
    let mut warmed = ControlCore::new(CoreConfig::default(), &warmed_robot.feedback, T0, 1);
    let mut plain = warmed.clone();
    let mut scratch = warmed.clone();
    let (mut inf_w, mut inf_p) = (
        ScriptedInference::new(150_000_000),
        ScriptedInference::new(150_000_000),
    );
    let mut now = T0;
    let mut last_nudge: Option<NudgeSample> = None;
    let mut servo = 0;
    for i in 0..3_000usize {
        now += CONTROL_PERIOD_NS;
        let held = (i / 250) % 2 == 1;
        let nudge = NudgeSample {
            received_ns: now,
            button: held,
            position: Vector3::new(0.0, 0.02 * (i % 250) as f64 / 250.0, 0.0),
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.001 * (i % 250) as f64),
            gripper: held.then_some(0.5),
        };
        warmed.warm(
            &mut scratch,
            &CycleInput {
                now_ns: now,
                robot: &warmed_robot.feedback,
                nudge: last_nudge.as_ref(),
                chunk: None,
            },
        );
        let (chunk_w, chunk_p) = (inf_w.poll(now), inf_p.poll(now));
        let out_w = warmed.step(&CycleInput {
            now_ns: now,
            robot: &warmed_robot.feedback,
            nudge: Some(&nudge),
            chunk: chunk_w.as_ref(),
        });
        let out_p = plain.step(&CycleInput {
            now_ns: now,
            robot: &plain_robot.feedback,
            nudge: Some(&nudge),
            chunk: chunk_p.as_ref(),
        });
        assert_eq!(format!("{out_w:?}"), format!("{out_p:?}"), "cycle {i}");
        if let Some(r) = &out_w.request {
            inf_w.request(r, now);
        }
        if let Some(r) = &out_p.request {
            inf_p.request(r, now);
        }
        servo += usize::from(matches!(out_w.command, Command::Servo { .. }));
        warmed_robot.apply(&out_w.command, now);
        plain_robot.apply(&out_p.command, now);
        last_nudge = Some(nudge);
    }
    assert!(servo > 2_900, "the cores servoed {servo} of 3 000 cycles");
    assert_eq!(warmed.cycles, plain.cycles);
}
