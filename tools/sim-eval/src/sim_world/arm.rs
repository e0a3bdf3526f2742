//! The world's arm: the UR10 controller physics of [`ur_sim::arm::Arm`] (inverse
//! kinematics nearest the current joints, servoj tracking with its lag, joint speed and
//! acceleration limits, protective stops, the gripper's stroke rate) driven directly, one
//! `servoj` per 8 ms control cycle, as the servo program on the controller does.

use shm_types::action::Action;
use shm_types::pose::Pose;
use ur_sim::arm::{Arm, ArmConfig, Fault, ServoError, ServoParams};
use ur_sim::kinematics::{self, Joints};

/// The arm's settings (the parts of the controller's configuration an episode depends on).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmSettings {
    /// servoj parameters of every command (the servo program's: t 8 ms, lookahead 0.1 s,
    /// gain 300).
    pub servo: ServoParams,
    /// Gripper speed, full strokes per second (a Robotiq 2F-85 closes in about 0.6 s).
    pub gripper_speed: f64,
    /// Joint acceleration limit, rad/s².
    pub accel_limit: f64,
}

impl Default for ArmSettings {
    fn default() -> Self {
        Self {
            servo: ServoParams::default(),
            gripper_speed: 1.6,
            accel_limit: 15.0,
        }
    }
}

/// Why the world's arm could not start.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ArmStartError {
    /// The start pose has no inverse-kinematics solution.
    #[error("start pose {0:?} is out of the UR10's reach")]
    Unreachable([f64; 6]),
}

/// The UR10 arm with the measured TCP pose kept as a [`Pose`].
#[derive(Clone, Debug)]
pub struct WorldArm {
    arm: Arm,
    settings: ArmSettings,
    tcp: Pose,
}

/// The joint configuration with the elbow up and the wrist over the table that puts the TCP
/// at `tcp` (the solution nearest the controller's default home joints).
pub fn start_joints(tcp: &Pose) -> Result<Joints, ArmStartError> {
    let pose = tcp.to_rtde();
    kinematics::inverse_near(&pose, &ArmConfig::default().initial_q)
        .ok_or(ArmStartError::Unreachable(pose))
}

impl WorldArm {
    /// An arm at rest with its TCP at `tcp`, powered and running, gripper open.
    pub fn new(settings: ArmSettings, tcp: &Pose) -> Result<Self, ArmStartError> {
        let cfg = ArmConfig {
            initial_q: start_joints(tcp)?,
            accel_limit: [settings.accel_limit; 6],
            gripper_speed: settings.gripper_speed,
            start_running: true,
            ..ArmConfig::default()
        };
        let arm = Arm::new(cfg);
        Ok(Self {
            tcp: Pose::from_rtde(&arm.tcp_pose()),
            arm,
            settings,
        })
    }

    /// The controller physics (joints, modes, faults).
    pub fn physics(&self) -> &Arm {
        &self.arm
    }

    /// Measured TCP pose.
    pub fn tcp(&self) -> &Pose {
        &self.tcp
    }

    /// Measured gripper opening, 0 … 1.
    pub fn gripper(&self) -> f64 {
        self.arm.gripper_opening()
    }

    /// The fault that stopped the arm, if it is in a protective stop.
    pub fn fault(&self) -> Option<Fault> {
        self.arm.fault()
    }

    /// One control cycle: a servoj to `command`'s pose and the gripper command, then `dt` s of
    /// physics. A non-finite command is not sent (the arm keeps its last target). Returns the
    /// fault when this command caused a protective stop.
    pub fn step(&mut self, command: &Action, dt: f64) -> Option<Fault> {
        let mut fault = None;
        if command.is_finite() {
            match self
                .arm
                .servo_tcp(&command.pose.to_rtde(), self.settings.servo)
            {
                Ok(()) => {}
                Err(ServoError::Fault(f)) => fault = Some(f),
                Err(ServoError::NotReady(_)) => {}
            }
            self.arm.set_gripper_target(command.gripper);
        }
        self.arm.step(dt);
        self.tcp = Pose::from_rtde(&self.arm.tcp_pose());
        fault
    }

    /// One control cycle with no new command (the arm keeps tracking its last target).
    pub fn idle(&mut self, dt: f64) {
        self.arm.step(dt);
        self.tcp = Pose::from_rtde(&self.arm.tcp_pose());
    }

    /// Stops servoing (`stopj`): the arm decelerates to rest and holds.
    pub fn stop(&mut self, dt: f64) {
        self.arm.stop(4.0);
        self.arm.step(dt);
        self.tcp = Pose::from_rtde(&self.arm.tcp_pose());
    }
}
