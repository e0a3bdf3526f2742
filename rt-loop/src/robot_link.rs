//! The robot side of the loop as the process sees it: newest state in, one command out per
//! cycle. The RTDE client implements it for a real (or simulated) controller; tests may
//! implement it over the simulator's physics.

use shm_types::Pose;
use shm_types::rt_to_inference::RobotState;

use crate::control_core::{Command, RobotFeedback};

/// One robot connection.
pub trait RobotLink {
    /// Takes the newest state the controller sent, without blocking; returns whether `out` was
    /// updated. The link stamps `out.header.stamp_ns` with the local receive time.
    fn poll_state(&mut self, out: &mut RobotState) -> Result<bool, LinkError>;

    /// Sends this cycle's command; called once every cycle, [`Command::Idle`] included (a
    /// link whose controller needs a command every cycle sends a hold for it).
    fn send(&mut self, command: &Command) -> Result<(), LinkError>;

    /// Whether [`Self::wait_state`] can pace the loop: the link can sleep until the
    /// controller's next state arrives. The default cannot (the loop then keeps its timer).
    fn paces(&self) -> bool {
        false
    }

    /// Sleeps until the controller's next state can be taken or `timeout_ns` passed; returns
    /// whether it can be taken (the following [`Self::poll_state`] takes it). Only called
    /// when [`Self::paces`]; the default returns at once.
    fn wait_state(&mut self, timeout_ns: u64) -> Result<bool, LinkError> {
        let _ = timeout_ns;
        Ok(false)
    }

    /// When the newest state taken by [`Self::poll_state`] reached this host (the kernel's
    /// receive stamp, CLOCK_MONOTONIC), if the link knows it.
    fn last_receive_ns(&self) -> Option<u64> {
        None
    }

    /// Ends the session after the loop stopped (the RTDE link stops the servo program).
    /// Called once, outside the real-time loop; the default does nothing.
    fn finish(&mut self) {}
}

/// A failed link operation (the loop counts it; the state watchdog stops the loop if the link
/// stays down).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// The connection is closed.
    #[error("robot connection closed")]
    Closed,
    /// The controller sent something that does not decode.
    #[error("robot sent a malformed message")]
    Malformed,
    /// The servo program on the controller is no longer running (its watchdog, an unreachable
    /// target, a stop from elsewhere).
    #[error("the servo program on the controller is not running")]
    ProgramStopped,
    /// The OS refused the operation.
    #[error("robot connection I/O error (errno {0})")]
    Io(i32),
}

/// The core's view of a published robot state.
pub fn feedback_of(state: &RobotState) -> RobotFeedback {
    RobotFeedback {
        received_ns: state.header.stamp_ns,
        tcp_pose: Pose::from_rtde(&state.tcp_pose),
        gripper: state.gripper,
        robot_mode: state.robot_mode,
        safety_mode: state.safety_mode,
    }
}
