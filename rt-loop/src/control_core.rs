//! The sans-IO control core: given the clock, the newest robot state, the newest nudge sample
//! and any new action chunk, it produces this cycle's command, chunk request and record step.
//!
//! Order within a cycle: watchdogs (robot mode, state freshness) → chunk intake → target from
//! the schedule → nudge filter tick → `a_corr = a_base ⊕ b` (offset bounded by the envelope)
//! → trajectory generator (a command within the envelope's limits that follows `a_corr`) →
//! envelope (box, speed, acceleration: the safety net) → command. Nothing here allocates.

use shm_types::dims::CONTROL_PERIOD_NS;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::ChunkRequest;
use shm_types::{Action, Offset, Pose};

use crate::chunk_schedule::{ChunkSchedule, Drive, PaceLimit, ScheduleConfig, Target};
use crate::command_stats::CommandStats;
use crate::envelope::{Envelope, EnvelopeConfig};
use crate::nudge_filter::{NudgeFilter, NudgeFilterConfig};
use crate::nudge_packet::NudgeSample;
use crate::trajectory::{Trajectory, TrajectoryConfig};
use shm_types::episode::StepControl;

/// RTDE `robot_mode` of a robot that runs programs.
pub const ROBOT_MODE_RUNNING: i32 = 7;
/// RTDE `safety_mode` NORMAL.
pub const SAFETY_MODE_NORMAL: i32 = 1;
/// RTDE `safety_mode` REDUCED (still allowed to move).
pub const SAFETY_MODE_REDUCED: i32 = 2;

/// The robot state the core needs, decoded at the RTDE edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotFeedback {
    /// Local monotonic time the state arrived, ns.
    pub received_ns: u64,
    /// Measured TCP pose.
    pub tcp_pose: Pose,
    /// Gripper opening, 0 … 1.
    pub gripper: f64,
    /// RTDE robot_mode.
    pub robot_mode: i32,
    /// RTDE safety_mode.
    pub safety_mode: i32,
}

impl RobotFeedback {
    /// Whether the robot may be commanded (running, normal or reduced safety mode).
    pub fn is_normal(&self) -> bool {
        self.robot_mode == ROBOT_MODE_RUNNING
            && (self.safety_mode == SAFETY_MODE_NORMAL || self.safety_mode == SAFETY_MODE_REDUCED)
    }

    /// The measured pose and gripper as an action.
    pub fn measured(&self) -> Action {
        Action::new(self.tcp_pose, self.gripper)
    }
}

/// Core parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoreConfig {
    /// Chunk scheduling.
    #[serde(default)]
    pub schedule: ScheduleConfig,
    /// Nudge filter.
    #[serde(default)]
    pub nudge: NudgeFilterConfig,
    /// Trajectory generator.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Safety envelope.
    #[serde(default)]
    pub envelope: EnvelopeConfig,
    /// Watchdogs.
    #[serde(default)]
    pub watchdog: WatchdogConfig,
}

/// Watchdog parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct WatchdogConfig {
    /// A robot state older than this stops commanding, s.
    pub state_timeout_s: f64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            state_timeout_s: 0.05,
        }
    }
}

impl CoreConfig {
    /// Checks every section.
    pub fn validate(&self) -> Result<(), String> {
        self.schedule.validate()?;
        self.nudge.validate()?;
        self.trajectory.validate()?;
        self.envelope.validate()?;
        let t = self.watchdog.state_timeout_s;
        if !(t.is_finite() && t > 0.0) {
            return Err(format!(
                "watchdog.state_timeout_s must be finite and > 0, got {t}"
            ));
        }
        Ok(())
    }
}

/// What the loop is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum LoopState {
    /// Holding the start pose until the first chunk arrives.
    WaitingForChunk = 0,
    /// Executing chunks.
    Running = 1,
    /// No fresh chunk: holding the last commanded pose.
    Holding = 2,
    /// Stopped (see [`StopReason`]); nothing more is commanded.
    Stopped = 3,
}

/// Why the loop stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// No chunk came within the hold timeout.
    Starved,
    /// The robot state went stale.
    StaleState,
    /// The robot left normal mode (protective stop, e-stop, not running).
    RobotNotNormal {
        /// RTDE robot_mode seen.
        robot_mode: i32,
        /// RTDE safety_mode seen.
        safety_mode: i32,
    },
    /// The robot started outside the workspace box.
    OutsideWorkspace,
    /// A stop was requested (shutdown).
    Requested,
}

/// The command for the robot this cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Servo to this pose and gripper opening.
    Servo {
        /// TCP pose target.
        pose: Pose,
        /// Gripper opening.
        gripper: f64,
    },
    /// Stop servoing, decelerating (sent once when the loop stops while commanding).
    Stop,
    /// Send nothing.
    Idle,
}

/// One executed action step (10 Hz), for the recorder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepSample {
    /// Time the step began, ns.
    pub stamp_ns: u64,
    /// Chunk sequence.
    pub chunk_seq: u64,
    /// Index of the action in the chunk.
    pub index_in_chunk: u32,
    /// The chunk's action for this step (uncorrected).
    pub a_base: Action,
    /// The offset in effect.
    pub offset: Offset,
    /// `a_base ⊕ b`.
    pub a_corr: Action,
    /// The action commanded after the envelope.
    pub executed: Action,
    /// Whether a correction was active.
    pub mask: bool,
    /// The measured robot pose and gripper.
    pub measured: Action,
    /// The cycles since the previous step: count, envelope clamps, largest deviation.
    pub control: StepControl,
}

/// Everything one cycle produces.
#[derive(Clone, Copy, Debug)]
pub struct CycleOutput {
    /// The robot command.
    pub command: Command,
    /// A chunk request to publish.
    pub request: Option<ChunkRequest>,
    /// An executed step to record.
    pub step: Option<StepSample>,
    /// Loop state after the cycle.
    pub state: LoopState,
    /// The reason, once stopped.
    pub stop_reason: Option<StopReason>,
    /// The offset applied this cycle.
    pub offset: Offset,
    /// The nudge button is held.
    pub nudge_active: bool,
    /// A chunk was accepted this cycle.
    pub chunk_accepted: bool,
}

/// Inputs of one cycle.
#[derive(Clone, Copy, Debug)]
pub struct CycleInput<'a> {
    /// Clock, ns.
    pub now_ns: u64,
    /// Newest robot state received.
    pub robot: &'a RobotFeedback,
    /// Newest nudge sample received (any age).
    pub nudge: Option<&'a NudgeSample>,
    /// A chunk received this cycle.
    pub chunk: Option<&'a ActionChunk>,
}

/// The core.
#[derive(Clone, Debug)]
pub struct ControlCore {
    config: CoreConfig,
    schedule: ChunkSchedule,
    filter: NudgeFilter,
    trajectory: Trajectory,
    envelope: Envelope,
    stats: CommandStats,
    state: LoopState,
    stop_reason: Option<StopReason>,
    stop_requested: bool,
    commanding: bool,
    episode: u64,
    /// Cycles run.
    pub cycles: u64,
}

impl ControlCore {
    /// A core starting from the measured robot state. The config must be valid.
    pub fn new(config: CoreConfig, robot: &RobotFeedback, now_ns: u64, episode: u64) -> Self {
        let start = robot.measured();
        let mut core = Self {
            config,
            schedule: ChunkSchedule::new(config.schedule, start, now_ns).paced(
                PaceLimit::from_envelope(config.schedule.pace_fraction, &config.envelope),
            ),
            filter: NudgeFilter::new(config.nudge),
            trajectory: Trajectory::new(config.trajectory, &config.envelope, robot.tcp_pose),
            envelope: Envelope::new(config.envelope, robot.tcp_pose),
            stats: CommandStats::default(),
            state: LoopState::WaitingForChunk,
            stop_reason: None,
            stop_requested: false,
            commanding: false,
            episode,
            cycles: 0,
        };
        if !config.envelope.contains(&robot.tcp_pose.position) {
            core.stop(StopReason::OutsideWorkspace);
        }
        core
    }

    /// The configuration.
    pub fn config(&self) -> &CoreConfig {
        &self.config
    }

    /// The chunk schedule (counters, latency budget).
    pub fn schedule(&self) -> &ChunkSchedule {
        &self.schedule
    }

    /// The nudge filter (offset, counters).
    pub fn filter(&self) -> &NudgeFilter {
        &self.filter
    }

    /// The envelope (clamp counter, last command).
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// The trajectory generator (its state and how often the reference asked for more than
    /// the limits).
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// How the commands followed the corrected target: cycles, clamps, largest distance.
    pub fn stats(&self) -> &CommandStats {
        &self.stats
    }

    /// Loop state.
    pub fn state(&self) -> LoopState {
        self.state
    }

    /// Why the loop stopped, once it has.
    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop_reason
    }

    /// Asks the loop to stop safely at the next cycle.
    pub fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    fn stop(&mut self, reason: StopReason) {
        if self.state != LoopState::Stopped {
            self.state = LoopState::Stopped;
            self.stop_reason = Some(reason);
        }
    }

    /// Runs one cycle.
    pub fn step(&mut self, input: &CycleInput<'_>) -> CycleOutput {
        self.cycles += 1;
        let now = input.now_ns;
        let mut out = self.idle_output();
        self.check_watchdogs(now, input.robot);
        if self.state == LoopState::Stopped {
            // Sent once: the first stopped cycle after commanding.
            if self.commanding {
                self.commanding = false;
                out.command = Command::Stop;
            }
            return self.stopped_output(out);
        }
        self.exchange_chunks(input, &mut out);
        let target = self.schedule.target(now);
        self.state = self.state_for(target.drive);
        if self.state == LoopState::Stopped {
            // Starved (held longer than allowed): the robot must stop.
            self.commanding = false;
            out.command = Command::Stop;
            return self.stopped_output(out);
        }
        self.servo(input, &target, &mut out);
        out
    }

    /// Brings the next [`Self::step`]'s code and data into the CPU's caches: copies this core
    /// into `scratch`, steps the copy with `input` and discards what it returns. This core
    /// does not change, so the step that follows gives what it would have given anyway; it
    /// runs in about a tenth of the time it takes after the loop slept (cold caches).
    /// No allocation.
    pub fn warm(&self, scratch: &mut ControlCore, input: &CycleInput<'_>) {
        scratch.clone_from(self);
        std::hint::black_box(scratch.step(input));
    }

    /// This cycle's output before anything is decided: no command, the state and offset as
    /// they stand.
    #[inline]
    fn idle_output(&self) -> CycleOutput {
        CycleOutput {
            command: Command::Idle,
            request: None,
            step: None,
            state: self.state,
            stop_reason: self.stop_reason,
            offset: *self.filter.offset(),
            nudge_active: self.filter.is_active(),
            chunk_accepted: false,
        }
    }

    /// The watchdogs, unless already stopped: a requested stop, a robot out of normal mode or
    /// a stale robot state stops the loop. In the last two cases the loop no longer counts as
    /// commanding, so no stop command follows.
    #[inline]
    fn check_watchdogs(&mut self, now: u64, robot: &RobotFeedback) {
        if self.state == LoopState::Stopped {
            return;
        }
        let timeout_ns = (self.config.watchdog.state_timeout_s * 1e9) as u64;
        if self.stop_requested {
            self.stop(StopReason::Requested);
        } else if !robot.is_normal() {
            self.commanding = false; // the controller has already stopped the robot
            self.stop(StopReason::RobotNotNormal {
                robot_mode: robot.robot_mode,
                safety_mode: robot.safety_mode,
            });
        } else if now.saturating_sub(robot.received_ns) > timeout_ns {
            self.commanding = false; // commands could not be checked against the robot
            self.stop(StopReason::StaleState);
        }
    }

    /// `out` with the stopped state and its reason filled in.
    #[inline]
    fn stopped_output(&self, mut out: CycleOutput) -> CycleOutput {
        out.state = self.state;
        out.stop_reason = self.stop_reason;
        out
    }

    /// Chunk intake: offers this cycle's chunk to the schedule and polls it for the next
    /// chunk request.
    #[inline]
    fn exchange_chunks(&mut self, input: &CycleInput<'_>, out: &mut CycleOutput) {
        let now = input.now_ns;
        if let Some(chunk) = input.chunk {
            out.chunk_accepted = self.schedule.offer(chunk, now).is_ok();
        }
        out.request = self
            .schedule
            .poll_request(now, input.robot.received_ns, self.episode);
    }

    /// The loop state for what drives the target; a starved schedule stops the loop.
    #[inline]
    fn state_for(&mut self, drive: Drive) -> LoopState {
        match drive {
            Drive::WaitingForFirstChunk => LoopState::WaitingForChunk,
            Drive::Chunk => LoopState::Running,
            Drive::Holding => LoopState::Holding,
            Drive::Starved => {
                self.stop(StopReason::Starved);
                LoopState::Stopped
            }
        }
    }

    /// Commands the corrected, enveloped target and, on a new action step, the record of it.
    #[inline]
    fn servo(&mut self, input: &CycleInput<'_>, target: &Target, out: &mut CycleOutput) {
        let now = input.now_ns;
        let robot = input.robot;
        let clamps_before = self.envelope.clamps + self.trajectory.outside_box;
        let mut offset = *self.filter.update(now, input.nudge);
        self.envelope.clamp_offset(&mut offset);
        let a_corr = offset.apply(&target.action);
        let dt_s = CONTROL_PERIOD_NS as f64 * 1e-9;
        let shaped = self.trajectory.next(&a_corr.pose, dt_s);
        let pose = self.envelope.limit(&shaped, dt_s);
        let clamped = self.envelope.clamps + self.trajectory.outside_box > clamps_before;
        self.stats.count(&pose, &a_corr.pose, clamped);
        let gripper = if a_corr.gripper.is_finite() {
            a_corr.gripper.clamp(0.0, 1.0)
        } else {
            robot.gripper
        };
        self.commanding = true;
        out.command = Command::Servo { pose, gripper };
        out.offset = offset;
        out.nudge_active = self.filter.is_active();
        out.state = self.state;
        out.step = self.step_sample(now, robot, target, &offset, Action::new(pose, gripper));
    }

    /// The record of the step `target` entered this cycle (none when it entered none or no
    /// chunk is current): the chunk's own action for the step (not the interpolated target of
    /// this cycle), corrected by the offset in effect, and what was commanded.
    #[inline]
    fn step_sample(
        &mut self,
        now: u64,
        robot: &RobotFeedback,
        target: &Target,
        offset: &Offset,
        executed: Action,
    ) -> Option<StepSample> {
        let chunk_action = self
            .schedule
            .current()
            .map(|c| c.actions[target.index_in_chunk as usize]);
        let step_base = chunk_action.filter(|_| target.new_step)?;
        let control = self.stats.take_interval();
        Some(StepSample {
            stamp_ns: now,
            chunk_seq: target.chunk_seq,
            index_in_chunk: target.index_in_chunk,
            a_base: step_base,
            offset: *offset,
            a_corr: offset.apply(&step_base),
            executed,
            mask: self.filter.mask(),
            measured: robot.measured(),
            control,
        })
    }
}
