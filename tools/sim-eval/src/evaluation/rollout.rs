//! One closed-loop episode on the simulated clock: the world (UR10 physics, scene, camera),
//! rt-loop's own control core (chunk schedule, interpolation, nudge filter, envelope,
//! watchdogs), a chunk source standing in for the inference process, and optionally the
//! scripted teacher, whose device samples travel as nudge packets through
//! [`rt_loop::nudge_packet::NudgeIntake`] into the core's nudge filter, as in the process.
//!
//! Every 8 ms cycle, in the process's order: the robot state (measured at the start of the
//! cycle) goes to the source and the core; a new point cloud goes to the source; the teacher's
//! packet, if one is due, goes into the intake; a chunk whose simulated latency has passed is
//! offered to the core; the core's command drives the world for one cycle. With a writer the
//! episode is recorded as the processes record it: observations at 10 Hz (each point cloud
//! with the proprio at its stamp), executed steps and accepted chunks.

use super::chunk_source::{ChunkSource, empty_chunk};
use crate::sim_world::{SimWorld, WorldConfig};
use rt_loop::control_core::{
    Command, ControlCore, CoreConfig, CycleInput, LoopState, RobotFeedback, StopReason,
};
use rt_loop::nudge_packet::NudgeIntake;
use rt_loop::recorder::{chunk_record, step_record};
use shm_types::episode::{EpisodeError, EpisodeWriter, ObservationRecord};
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::RobotState;
use tabletop::judge::Judgement;
use tabletop::teacher::Teacher;

/// How a rollout runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutConfig {
    /// The world.
    pub world: WorldConfig,
    /// rt-loop's core parameters.
    pub core: CoreConfig,
    /// Longest episode, ns.
    pub max_duration_ns: u64,
    /// The episode ends early once the task has been judged a success this long, ns.
    pub success_hold_ns: u64,
    /// Episode number passed to the core (and on to chunk requests).
    pub episode: u64,
}

impl RolloutConfig {
    /// Defaults for a world: 25 s at most, ends 0.5 s after success.
    pub fn new(world: WorldConfig) -> Self {
        Self {
            world,
            core: CoreConfig::default(),
            max_duration_ns: 25_000_000_000,
            success_hold_ns: 500_000_000,
            episode: 1,
        }
    }
}

/// What a rollout did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutResult {
    /// The task's judgement at the end.
    pub judgement: Judgement,
    /// Simulated duration, ns.
    pub duration_ns: u64,
    /// Chunks the core accepted.
    pub chunks: u32,
    /// Chunk requests the source could not answer.
    pub source_errors: u32,
    /// Executed 10 Hz steps, and those with a correction active.
    pub steps: u32,
    /// Steps with a correction active.
    pub corrected_steps: u32,
    /// Teacher button presses.
    pub presses: u32,
    /// Why the core stopped, if it did.
    pub stop_reason: Option<StopReason>,
    /// Whether the arm went into a protective stop.
    pub protective_stop: bool,
}

impl RolloutResult {
    /// Success by the task's rule.
    pub fn success(&self) -> bool {
        self.judgement.success
    }
}

/// The robot state rt-loop would publish for the arm's current measurement.
fn robot_state(world: &SimWorld, seq: u64) -> RobotState {
    let arm = world.arm().physics();
    RobotState {
        header: Header::new(seq, world.now_ns()),
        controller_time_s: world.now_ns() as f64 * 1e-9,
        tcp_pose: world.arm().tcp().to_rtde(),
        target_tcp_pose: arm.target_tcp_pose(),
        joint_positions: *arm.q(),
        joint_velocities: *arm.qd(),
        gripper: world.arm().gripper(),
        robot_mode: arm.robot_mode(),
        safety_mode: arm.safety_mode(),
        runtime_state: 0,
        flags: 0,
    }
}

fn feedback(state: &RobotState) -> RobotFeedback {
    RobotFeedback {
        received_ns: state.header.stamp_ns,
        tcp_pose: shm_types::pose::Pose::from_rtde(&state.tcp_pose),
        gripper: state.gripper,
        robot_mode: state.robot_mode,
        safety_mode: state.safety_mode,
    }
}

/// Runs one episode. The source is reset with the world's seed first. With a teacher its
/// packets go through the nudge intake and filter; with a writer the episode is recorded (the
/// caller finishes the writer with the outcome).
pub fn run_rollout(
    cfg: &RolloutConfig,
    source: &mut dyn ChunkSource,
    mut teacher: Option<&mut Teacher>,
    mut writer: Option<&mut EpisodeWriter>,
) -> Result<RolloutResult, EpisodeError> {
    source.reset(crate::sim_world::sub_seed(cfg.world.seed, 7));
    let mut world = SimWorld::new(cfg.world);
    let mut seq = 1u64;
    let mut state = robot_state(&world, seq);
    let mut core = ControlCore::new(cfg.core, &feedback(&state), world.now_ns(), cfg.episode);
    let mut intake = NudgeIntake::new();
    let mut pending: Box<ActionChunk> = Box::new(empty_chunk());
    let mut pending_due: Option<u64> = None;
    let mut result = RolloutResult {
        judgement: world.scene().judge(),
        duration_ns: 0,
        chunks: 0,
        source_errors: 0,
        steps: 0,
        corrected_steps: 0,
        presses: 0,
        stop_reason: None,
        protective_stop: false,
    };
    let mut success_since: Option<u64> = None;
    let mut cloud_seen = 0u64;
    loop {
        let now = world.now_ns();
        source.push_state(&state);
        let cloud = world.point_cloud();
        if cloud.header.seq != cloud_seen && cfg.world.camera_on {
            cloud_seen = cloud.header.seq;
            source.push_cloud(cloud);
            if let Some(w) = writer.as_deref_mut() {
                w.observation(&ObservationRecord {
                    stamp_ns: cloud.header.stamp_ns,
                    points: cloud.valid().to_vec(),
                    proprio: world.proprio(),
                })?;
            }
        }
        if let Some(t) = teacher.as_deref_mut()
            && let Some(sample) = t.step(now, world.scene())
        {
            intake.offer(&sample.to_packet(), now);
        }
        let arrived = pending_due.is_some_and(|due| now >= due);
        if arrived {
            pending_due = None;
        }
        let out = core.step(&CycleInput {
            now_ns: now,
            robot: &feedback(&state),
            nudge: intake.latest(),
            chunk: arrived.then_some(&*pending),
        });
        if out.chunk_accepted {
            result.chunks += 1;
            if let Some(w) = writer.as_deref_mut() {
                w.chunk(&chunk_record(&pending))?;
            }
        }
        if let Some(req) = out.request {
            match source.answer(&req, &mut pending) {
                Ok(()) => pending_due = Some(now + source.latency_ns()),
                Err(_) => result.source_errors += 1,
            }
        }
        if let Some(s) = out.step {
            result.steps += 1;
            result.corrected_steps += u32::from(s.mask);
            if let Some(w) = writer.as_deref_mut() {
                w.step(&step_record(&s))?;
            }
        }
        let step = match out.command {
            Command::Servo { pose, gripper } => {
                world.step(&shm_types::action::Action::new(pose, gripper))
            }
            Command::Stop => world.step_stop(),
            Command::Idle => world.step_idle(),
        };
        result.protective_stop |= step.fault.is_some();
        seq += 1;
        state = robot_state(&world, seq);
        let now = world.now_ns();
        let judged = world.scene().judge();
        if judged.success {
            let since = *success_since.get_or_insert(now);
            if now - since >= cfg.success_hold_ns {
                break;
            }
        } else {
            success_since = None;
        }
        let stopped = out.state == LoopState::Stopped && !world.arm().physics().moving();
        if now >= cfg.max_duration_ns || stopped {
            break;
        }
    }
    result.judgement = world.scene().judge();
    result.duration_ns = world.now_ns();
    result.stop_reason = core.stop_reason();
    result.presses = teacher.map_or(0, |t| t.presses());
    Ok(result)
}
