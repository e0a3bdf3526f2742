//! The loop's [`RobotLink`] over RTDE: [`RtdeClient::try_receive`] in, one servo command out
//! per cycle. While the core sends nothing (waiting for the first chunk, after a stop) the link
//! keeps the servo program's watchdog fed with a hold command, so the arm stays where it is
//! and the program keeps running; [`RobotLink::finish`] ends the program. A state package
//! saying the program has ended makes the link report itself closed.

use shm_types::clock::monotonic_now_ns;
use shm_types::rt_to_inference::{FLAG_SCRIPT_RUNNING, RobotState};

use crate::control_core::Command;
use crate::robot_link::{LinkError, RobotLink};
use rtde::{RobotStateSample, RtdeClient, RtdeError, ScriptState, ServoCommand};

/// A started RTDE session with the servo program running, as the loop's robot.
#[derive(Debug)]
pub struct RtdeLink {
    client: RtdeClient,
    sample: RobotStateSample,
    sent_since_poll: bool,
    lost: bool,
    finished: bool,
    last_error: Option<RtdeError>,
}

fn link_error(e: &RtdeError) -> LinkError {
    match e {
        RtdeError::Closed | RtdeError::Timeout => LinkError::Closed,
        RtdeError::Io(io) => LinkError::Io(io.raw_os_error().unwrap_or(0)),
        RtdeError::Script(_) => LinkError::ProgramStopped,
        _ => LinkError::Malformed,
    }
}

impl RtdeLink {
    /// Wraps a connected client (see [`RtdeClient::connect`]) and waits for its next state
    /// package, so [`Self::sample`] holds the arm's pose from the start.
    pub fn new(mut client: RtdeClient) -> Result<Self, RtdeError> {
        let mut sample = RobotStateSample::default();
        client.receive(&mut sample)?;
        Ok(Self {
            client,
            sample,
            sent_since_poll: false,
            lost: false,
            finished: false,
            last_error: None,
        })
    }

    /// The client.
    pub fn client(&self) -> &RtdeClient {
        &self.client
    }

    /// The newest decoded state package.
    pub fn sample(&self) -> &RobotStateSample {
        &self.sample
    }

    /// The error that ended the connection, if it ended.
    pub fn last_error(&self) -> Option<&RtdeError> {
        self.last_error.as_ref()
    }

    fn fail(&mut self, e: RtdeError) -> LinkError {
        let l = link_error(&e);
        self.lost = true;
        self.last_error = Some(e);
        l
    }

    fn write(&mut self, cmd: ServoCommand) -> Result<(), LinkError> {
        if self.lost {
            return Err(LinkError::Closed);
        }
        self.sent_since_poll = true;
        match self.client.send(&cmd) {
            Ok(()) => Ok(()),
            // A refused command (non-finite target) is not a lost connection: hold instead.
            Err(RtdeError::InvalidCommand(_)) => self
                .client
                .send(&self.hold())
                .map_err(|e| self.fail(e))
                .and(Err(LinkError::Malformed)),
            Err(e) => Err(self.fail(e)),
        }
    }

    fn hold(&self) -> ServoCommand {
        ServoCommand {
            target_tcp_pose: self.sample.actual_tcp_pose,
            gripper: -1.0,
            active: false,
            watchdog: self.client.next_watchdog(),
        }
    }
}

/// Copies a decoded state package into the published state (local receive stamp in `now_ns`).
pub fn fill_state(s: &RobotStateSample, now_ns: u64, out: &mut RobotState) {
    out.header.stamp_ns = now_ns;
    out.controller_time_s = s.timestamp;
    out.tcp_pose = s.actual_tcp_pose;
    out.target_tcp_pose = s.target_tcp_pose;
    out.joint_positions = s.actual_q;
    out.joint_velocities = s.actual_qd;
    out.gripper = s.gripper_opening;
    out.robot_mode = s.robot_mode;
    out.safety_mode = s.safety_mode;
    out.runtime_state = s.runtime_state;
    let running =
        s.program_running() && matches!(s.script_state, ScriptState::Ready | ScriptState::Servoing);
    out.flags = if running { FLAG_SCRIPT_RUNNING } else { 0 };
}

impl RobotLink for RtdeLink {
    fn poll_state(&mut self, out: &mut RobotState) -> Result<bool, LinkError> {
        if self.lost {
            return Err(LinkError::Closed);
        }
        // The last cycle sent nothing: feed the program's watchdog with a hold.
        if !self.sent_since_poll {
            let hold = self.hold();
            self.write(hold)?;
        }
        self.sent_since_poll = false;
        match self.client.try_receive(&mut self.sample) {
            Ok(false) => Ok(false),
            Ok(true) => {
                fill_state(&self.sample, monotonic_now_ns(), out);
                if matches!(
                    self.sample.script_state,
                    ScriptState::Ready | ScriptState::Servoing
                ) {
                    Ok(true)
                } else {
                    // The servo program ended (its watchdog, an unreachable target, a stop from
                    // elsewhere): nothing executes commands any more, so the link is dead and
                    // the loop's state watchdog stops it.
                    Err(self.fail(RtdeError::Script("the servo program is no longer running")))
                }
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    fn paces(&self) -> bool {
        true
    }

    fn wait_state(&mut self, timeout_ns: u64) -> Result<bool, LinkError> {
        if self.lost {
            return Err(LinkError::Closed);
        }
        self.client
            .wait_readable(timeout_ns)
            .map_err(|e| self.fail(e))
    }

    fn last_receive_ns(&self) -> Option<u64> {
        self.client.last_receive_ns()
    }

    fn send(&mut self, command: &Command) -> Result<(), LinkError> {
        let watchdog = self.client.next_watchdog();
        let cmd = match command {
            Command::Servo { pose, gripper } => ServoCommand {
                target_tcp_pose: pose.to_rtde(),
                gripper: *gripper,
                active: true,
                watchdog,
            },
            // Hold: the program decelerates (stopj) and stays ready.
            Command::Stop | Command::Idle => self.hold(),
        };
        self.write(cmd)
    }

    fn finish(&mut self) {
        if std::mem::replace(&mut self.finished, true) {
            return;
        }
        if !self.lost {
            // Hold first so the arm decelerates even if the stop package is lost.
            let hold = self.hold();
            let _ = self.client.send(&hold);
            let _ = self.client.stop_program();
        }
    }
}

impl Drop for RtdeLink {
    /// However the loop ended (a panic unwinding through it included), the servo program is
    /// told to hold and stop, once.
    fn drop(&mut self) {
        self.finish();
    }
}
