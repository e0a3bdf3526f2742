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
use rt_loop::command_stats::CommandStats;
use rt_loop::control_core::{
    Command, ControlCore, CoreConfig, CycleInput, CycleOutput, LoopState, StopReason,
};
use rt_loop::nudge_packet::NudgeIntake;
use rt_loop::recorder::{chunk_record, step_record};
use rt_loop::robot_link::feedback_of;
use shm_types::episode::{EpisodeError, EpisodeWriter, ObservationRecord};
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::RobotState;
use tabletop::judge::Judgement;
use tabletop::scene::SceneEvents;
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
    /// How rt-loop's commands followed the corrected target (cycles, envelope clamps,
    /// largest distance).
    pub command: CommandStats,
    /// What happened in the scene (grasps tried and why they failed, pushes, releases).
    pub events: SceneEvents,
}

impl RolloutResult {
    /// Success by the task's rule.
    pub fn success(&self) -> bool {
        self.judgement.success
    }

    /// How it failed, in words: the judgement, and where the object was never held why the
    /// last grasp failed, and why the loop stopped if it did; empty on success.
    pub fn failure(&self) -> String {
        if self.success() {
            return String::new();
        }
        let mut why = self.judgement.reason.to_string();
        if self.events.grasps == 0 {
            match self.events.last_grasp_failure {
                Some(f) => why.push_str(&format!(" (never held: grasp {f:?})")),
                None => why.push_str(" (never held: no grasp tried)"),
            }
        }
        if let Some(stop) = self.stop_reason {
            why.push_str(&format!(" (loop stopped: {stop:?})"));
        }
        why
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
    let mut ep = Episode::new(cfg);
    let mut success_since: Option<u64> = None;
    loop {
        let now = ep.world.now_ns();
        ep.sense(cfg, source, writer.as_deref_mut())?;
        if let Some(t) = teacher.as_deref_mut()
            && let Some(sample) = t.step(now, ep.world.scene())
        {
            ep.intake.offer(&sample.to_packet(), now);
        }
        let out = ep.control(now, source, writer.as_deref_mut())?;
        ep.actuate(out.command);
        let now = ep.world.now_ns();
        let judged = ep.world.scene().judge();
        if judged.success {
            let since = *success_since.get_or_insert(now);
            if now - since >= cfg.success_hold_ns {
                break;
            }
        } else {
            success_since = None;
        }
        let stopped = out.state == LoopState::Stopped && !ep.world.arm().physics().moving();
        if now >= cfg.max_duration_ns || stopped {
            break;
        }
    }
    let mut result = ep.result;
    result.judgement = ep.world.scene().judge();
    result.duration_ns = ep.world.now_ns();
    result.stop_reason = ep.core.stop_reason();
    result.command = *ep.core.stats();
    result.events = *ep.world.scene().events();
    result.presses = teacher.map_or(0, |t| t.presses());
    Ok(result)
}

/// A rollout under way: the world, rt-loop's core with its nudge intake, the chunk on its
/// way from the source, and the counts so far.
struct Episode {
    world: SimWorld,
    core: ControlCore,
    intake: NudgeIntake,
    /// The last chunk the source answered, offered to the core once `pending_due` is reached.
    pending: Box<ActionChunk>,
    pending_due: Option<u64>,
    /// Sequence number of `state`.
    seq: u64,
    /// The robot state measured at the start of this cycle.
    state: RobotState,
    /// Sequence number of the last point cloud handed to the source.
    cloud_seen: u64,
    result: RolloutResult,
}

impl Episode {
    /// The world and the core at the start of the episode.
    fn new(cfg: &RolloutConfig) -> Self {
        let world = SimWorld::new(cfg.world);
        let seq = 1u64;
        let state = robot_state(&world, seq);
        let core = ControlCore::new(cfg.core, &feedback_of(&state), world.now_ns(), cfg.episode);
        let result = RolloutResult {
            judgement: world.scene().judge(),
            duration_ns: 0,
            chunks: 0,
            source_errors: 0,
            steps: 0,
            corrected_steps: 0,
            presses: 0,
            stop_reason: None,
            protective_stop: false,
            command: CommandStats::default(),
            events: SceneEvents::default(),
        };
        Self {
            world,
            core,
            intake: NudgeIntake::new(),
            pending: Box::new(empty_chunk()),
            pending_due: None,
            seq,
            state,
            cloud_seen: 0,
            result,
        }
    }

    /// The robot state to the source, and a new point cloud (with the camera on), recorded
    /// as an observation with the proprio at its stamp.
    fn sense(
        &mut self,
        cfg: &RolloutConfig,
        source: &mut dyn ChunkSource,
        writer: Option<&mut EpisodeWriter>,
    ) -> Result<(), EpisodeError> {
        source.push_state(&self.state);
        let cloud = self.world.point_cloud();
        if cloud.header.seq != self.cloud_seen && cfg.world.camera_on {
            self.cloud_seen = cloud.header.seq;
            source.push_cloud(cloud);
            if let Some(w) = writer {
                w.observation(&ObservationRecord {
                    stamp_ns: cloud.header.stamp_ns,
                    points: cloud.valid().to_vec(),
                    proprio: self.world.proprio(),
                })?;
            }
        }
        Ok(())
    }

    /// One step of the core, offered the pending chunk once its latency has passed; the
    /// accepted chunk and the executed step are counted and recorded, a chunk request goes to
    /// the source.
    fn control(
        &mut self,
        now: u64,
        source: &mut dyn ChunkSource,
        mut writer: Option<&mut EpisodeWriter>,
    ) -> Result<CycleOutput, EpisodeError> {
        let arrived = self.pending_due.is_some_and(|due| now >= due);
        if arrived {
            self.pending_due = None;
        }
        let out = self.core.step(&CycleInput {
            now_ns: now,
            robot: &feedback_of(&self.state),
            nudge: self.intake.latest(),
            chunk: arrived.then_some(&*self.pending),
        });
        if out.chunk_accepted {
            self.result.chunks += 1;
            if let Some(w) = writer.as_deref_mut() {
                w.chunk(&chunk_record(&self.pending))?;
            }
        }
        if let Some(req) = out.request {
            match source.answer(&req, &mut self.pending) {
                Ok(()) => self.pending_due = Some(now + source.latency_ns()),
                Err(_) => self.result.source_errors += 1,
            }
        }
        if let Some(s) = out.step {
            self.result.steps += 1;
            self.result.corrected_steps += u32::from(s.mask);
            if let Some(w) = writer {
                w.step(&step_record(&s))?;
            }
        }
        Ok(out)
    }

    /// Drives the world one cycle with the core's command and measures the next robot state.
    fn actuate(&mut self, command: Command) {
        let step = match command {
            Command::Servo { pose, gripper } => self
                .world
                .step(&shm_types::action::Action::new(pose, gripper)),
            Command::Stop => self.world.step_stop(),
            Command::Idle => self.world.step_idle(),
        };
        self.result.protective_stop |= step.fault.is_some();
        self.seq += 1;
        self.state = robot_state(&self.world, self.seq);
    }
}
