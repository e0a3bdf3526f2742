//! The UR10 arm as a client sees it: joint state, servoj tracking, speed and acceleration
//! limits, protective stops, robot and safety modes, and a Robotiq 2F-85-style gripper.
//! Sans-IO: [`Arm::step`] advances it by a time step the caller passes.

use super::kinematics::{self, JOINT_POSITION_LIMIT, JOINT_SPEED_LIMIT, Joints};

/// `robot_mode` values.
pub mod robot_mode {
    /// Powered off.
    pub const POWER_OFF: i32 = 3;
    /// Powered on, brakes engaged.
    pub const IDLE: i32 = 5;
    /// Brakes released, ready to move.
    pub const RUNNING: i32 = 7;
}

/// `safety_mode` values.
pub mod safety_mode {
    /// Normal.
    pub const NORMAL: i32 = 1;
    /// Protective stop.
    pub const PROTECTIVE_STOP: i32 = 3;
    /// The robot's emergency-stop button is pressed.
    pub const ROBOT_EMERGENCY_STOP: i32 = 7;
}

/// Why the arm stopped on its own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// A servo target would need joint `joint` to move faster than its limit.
    JointSpeedLimit {
        /// Joint index.
        joint: usize,
        /// Speed the target implies, rad/s.
        speed: f64,
    },
    /// A servo target outside ±360° or not finite.
    JointPositionLimit {
        /// Joint index.
        joint: usize,
    },
    /// A TCP target with no inverse-kinematics solution.
    Unreachable,
    /// A script or a safety input asked for a protective stop.
    Requested,
}

/// Why a servo command was refused without a fault (the arm cannot move now).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NotReady {
    /// Not powered on with brakes released.
    NotRunning,
    /// In a protective stop.
    ProtectiveStop,
    /// The emergency stop is pressed.
    EmergencyStop,
}

/// servoj parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoParams {
    /// Time the target is meant for, s (8 ms on a CB3).
    pub t: f64,
    /// Lookahead time, s (0.03–0.2): smooths the target and lengthens the lag.
    pub lookahead: f64,
    /// Gain (100–2000): stiffness of the tracking.
    pub gain: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            t: 0.008,
            lookahead: 0.1,
            gain: 300.0,
        }
    }
}

impl ServoParams {
    /// Time constant of the tracking: `lookahead · 100 / gain`, within [4 ms, 200 ms]
    /// (about 33 ms for the defaults, close to the lag users measure on a CB3).
    pub fn time_constant(&self) -> f64 {
        let la = self.lookahead.clamp(0.03, 0.2);
        let g = self.gain.clamp(100.0, 2000.0);
        (la * 100.0 / g).clamp(0.004, 0.2)
    }
}

/// Arm configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    /// Joint positions at start, rad.
    pub initial_q: Joints,
    /// Joint speed limits, rad/s.
    pub speed_limit: [f64; 6],
    /// Joint acceleration limits, rad/s².
    pub accel_limit: [f64; 6],
    /// Deceleration of a protective stop, rad/s².
    pub stop_decel: f64,
    /// Gripper speed, full strokes per second.
    pub gripper_speed: f64,
    /// Start powered on with brakes released (false: powered off).
    pub start_running: bool,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            // A "home" above a table: TCP about 0.7 m in front of the base, pointing down.
            initial_q: [0.0, -1.7, 1.7, -1.57, -1.57, 0.0],
            speed_limit: JOINT_SPEED_LIMIT,
            accel_limit: [15.0; 6],
            stop_decel: 10.0,
            gripper_speed: 1.6,
            start_running: true,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Motion {
    Hold,
    Servo,
    Stop(f64),
}

/// The arm.
#[derive(Clone, Debug)]
pub struct Arm {
    cfg: ArmConfig,
    q: Joints,
    qd: Joints,
    target_q: Joints,
    target_qd: Joints,
    last_servo_target: Option<Joints>,
    servo: ServoParams,
    motion: Motion,
    robot_mode: i32,
    safety_mode: i32,
    fault: Option<Fault>,
    gripper: f64,
    gripper_target: f64,
}

impl Arm {
    /// An arm at rest at `cfg.initial_q`.
    pub fn new(cfg: ArmConfig) -> Self {
        let q = cfg.initial_q;
        let robot_mode = if cfg.start_running {
            robot_mode::RUNNING
        } else {
            robot_mode::POWER_OFF
        };
        Self {
            q,
            qd: [0.0; 6],
            target_q: q,
            target_qd: [0.0; 6],
            last_servo_target: None,
            servo: ServoParams::default(),
            motion: Motion::Hold,
            robot_mode,
            safety_mode: safety_mode::NORMAL,
            fault: None,
            gripper: 1.0,
            gripper_target: 1.0,
            cfg,
        }
    }

    /// Can the arm take motion commands now.
    pub fn ready(&self) -> Result<(), NotReady> {
        if self.safety_mode == safety_mode::PROTECTIVE_STOP {
            Err(NotReady::ProtectiveStop)
        } else if self.safety_mode == safety_mode::ROBOT_EMERGENCY_STOP {
            Err(NotReady::EmergencyStop)
        } else if self.robot_mode != robot_mode::RUNNING {
            Err(NotReady::NotRunning)
        } else {
            Ok(())
        }
    }

    /// One servoj call in joint space. A target that needs more than a joint's speed limit
    /// (or lies outside ±360°) triggers a protective stop and returns the fault.
    pub fn servo_joints(&mut self, target: &Joints, p: ServoParams) -> Result<(), ServoError> {
        self.ready().map_err(ServoError::NotReady)?;
        let t = p.t.max(0.002);
        let from = match (self.motion, self.last_servo_target) {
            (Motion::Servo, Some(prev)) => prev,
            _ => self.q,
        };
        for j in 0..6 {
            if !target[j].is_finite() || target[j].abs() > JOINT_POSITION_LIMIT {
                return Err(ServoError::Fault(
                    self.protective_stop(Fault::JointPositionLimit { joint: j }),
                ));
            }
            let speed = (target[j] - from[j]).abs() / t;
            if speed > self.cfg.speed_limit[j] {
                return Err(ServoError::Fault(
                    self.protective_stop(Fault::JointSpeedLimit { joint: j, speed }),
                ));
            }
        }
        self.last_servo_target = Some(*target);
        self.servo = p;
        self.motion = Motion::Servo;
        Ok(())
    }

    /// One servoj call to a TCP pose (inverse kinematics nearest to the current joints). An
    /// unreachable pose triggers a protective stop.
    pub fn servo_tcp(&mut self, pose: &[f64; 6], p: ServoParams) -> Result<(), ServoError> {
        self.ready().map_err(ServoError::NotReady)?;
        let near = self
            .last_servo_target
            .filter(|_| self.motion == Motion::Servo)
            .unwrap_or(self.q);
        match kinematics::inverse_near(pose, &near) {
            Some(q) => self.servo_joints(&q, p),
            None => Err(ServoError::Fault(self.protective_stop(Fault::Unreachable))),
        }
    }

    /// Decelerates to rest (`stopj(a)`), then holds.
    pub fn stop(&mut self, decel: f64) {
        if self.motion != Motion::Hold {
            self.motion = Motion::Stop(decel.clamp(0.5, 40.0));
        }
        self.last_servo_target = None;
    }

    /// Enters a protective stop: the arm brakes to rest and refuses motion until unlocked.
    pub fn protective_stop(&mut self, fault: Fault) -> Fault {
        self.safety_mode = safety_mode::PROTECTIVE_STOP;
        self.fault = Some(fault);
        self.motion = Motion::Stop(self.cfg.stop_decel);
        self.last_servo_target = None;
        fault
    }

    /// The emergency-stop button: the arm brakes to rest (stop category 1) and refuses motion
    /// until the button is released and the arm powered on again.
    pub fn emergency_stop(&mut self) {
        self.safety_mode = safety_mode::ROBOT_EMERGENCY_STOP;
        self.motion = Motion::Stop(self.cfg.stop_decel);
        self.last_servo_target = None;
    }

    /// Releases the emergency-stop button: the arm is left powered off (power on and brake
    /// release through the dashboard, as on a real controller).
    pub fn release_emergency_stop(&mut self) {
        if self.safety_mode == safety_mode::ROBOT_EMERGENCY_STOP {
            self.safety_mode = safety_mode::NORMAL;
            self.power_off();
        }
    }

    /// Leaves a protective stop.
    pub fn unlock_protective_stop(&mut self) {
        if self.safety_mode == safety_mode::PROTECTIVE_STOP {
            self.safety_mode = safety_mode::NORMAL;
            self.fault = None;
        }
    }

    /// Powers on (brakes stay engaged: idle).
    pub fn power_on(&mut self) {
        if self.robot_mode == robot_mode::POWER_OFF {
            self.robot_mode = robot_mode::IDLE;
        }
    }

    /// Powers off (the arm stops where it is).
    pub fn power_off(&mut self) {
        self.robot_mode = robot_mode::POWER_OFF;
        self.motion = Motion::Hold;
        self.qd = [0.0; 6];
        self.target_q = self.q;
        self.target_qd = [0.0; 6];
        self.last_servo_target = None;
    }

    /// Releases the brakes (powered on → running).
    pub fn brake_release(&mut self) -> bool {
        if self.robot_mode == robot_mode::IDLE {
            self.robot_mode = robot_mode::RUNNING;
        }
        self.robot_mode == robot_mode::RUNNING
    }

    /// Commands the gripper opening, 0 closed … 1 open (values outside are clamped).
    pub fn set_gripper_target(&mut self, opening: f64) {
        if opening.is_finite() {
            self.gripper_target = opening.clamp(0.0, 1.0);
        }
    }

    /// Advances by `dt` seconds.
    #[allow(clippy::needless_range_loop)] // per-joint arithmetic over several arrays
    pub fn step(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let g = (self.gripper_target - self.gripper)
            .clamp(-self.cfg.gripper_speed * dt, self.cfg.gripper_speed * dt);
        self.gripper += g;
        if self.robot_mode != robot_mode::RUNNING {
            self.qd = [0.0; 6];
            return;
        }
        match self.motion {
            Motion::Hold => {
                self.qd = [0.0; 6];
                self.target_q = self.q;
                self.target_qd = [0.0; 6];
            }
            Motion::Servo => {
                let tgt = self.last_servo_target.unwrap_or(self.q);
                let tau = self.servo.time_constant();
                for j in 0..6 {
                    let v_des = ((tgt[j] - self.q[j]) / tau)
                        .clamp(-self.cfg.speed_limit[j], self.cfg.speed_limit[j]);
                    let dv = self.cfg.accel_limit[j] * dt;
                    let v = v_des.clamp(self.qd[j] - dv, self.qd[j] + dv);
                    self.q[j] += 0.5 * (self.qd[j] + v) * dt;
                    self.qd[j] = v;
                    self.target_qd[j] = (tgt[j] - self.target_q[j]) / dt;
                }
                self.target_q = tgt;
            }
            Motion::Stop(decel) => {
                let dv = decel * dt;
                let mut moving = false;
                for j in 0..6 {
                    let v = if self.qd[j] > 0.0 {
                        (self.qd[j] - dv).max(0.0)
                    } else {
                        (self.qd[j] + dv).min(0.0)
                    };
                    self.q[j] += 0.5 * (self.qd[j] + v) * dt;
                    self.qd[j] = v;
                    moving |= v != 0.0;
                }
                self.target_q = self.q;
                self.target_qd = self.qd;
                if !moving {
                    self.motion = Motion::Hold;
                }
            }
        }
    }

    /// Joint positions, rad.
    pub fn q(&self) -> &Joints {
        &self.q
    }
    /// Joint velocities, rad/s.
    pub fn qd(&self) -> &Joints {
        &self.qd
    }
    /// Servo target joints (what the controller is steering to).
    pub fn target_q(&self) -> &Joints {
        &self.target_q
    }
    /// Target joint velocities, rad/s.
    pub fn target_qd(&self) -> &Joints {
        &self.target_qd
    }
    /// Measured TCP (flange) pose.
    pub fn tcp_pose(&self) -> [f64; 6] {
        kinematics::forward(&self.q)
    }
    /// Target TCP pose.
    pub fn target_tcp_pose(&self) -> [f64; 6] {
        kinematics::forward(&self.target_q)
    }
    /// `robot_mode`.
    pub fn robot_mode(&self) -> i32 {
        self.robot_mode
    }
    /// `safety_mode`.
    pub fn safety_mode(&self) -> i32 {
        self.safety_mode
    }
    /// The fault behind the current protective stop.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }
    /// Gripper opening, 0 closed … 1 open.
    pub fn gripper_opening(&self) -> f64 {
        self.gripper
    }
    /// Commanded gripper opening.
    pub fn gripper_target(&self) -> f64 {
        self.gripper_target
    }
    /// Whether any joint moves.
    pub fn moving(&self) -> bool {
        self.qd.iter().any(|v| v.abs() > 1e-9)
    }
    /// The configuration.
    pub fn config(&self) -> &ArmConfig {
        &self.cfg
    }
}

/// A refused servo command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServoError {
    /// The arm cannot move now.
    NotReady(NotReady),
    /// The command tripped a protective stop.
    Fault(Fault),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo_tracks_a_ramp_with_bounded_lag_and_limits_trip_a_stop() {
        let mut arm = Arm::new(ArmConfig::default());
        let q0 = *arm.q();
        let p = ServoParams::default();
        for k in 1..=250 {
            let mut t = q0;
            t[0] += 0.2 * k as f64 * 0.008; // 0.2 rad/s
            arm.servo_joints(&t, p).unwrap();
            arm.step(0.008);
        }
        let lag = q0[0] + 0.2 * 2.0 - arm.q()[0];
        assert!(lag > 0.0 && lag < 0.2 * 0.06, "lag {lag}");
        // A jump of 0.1 rad in 8 ms is 12.5 rad/s: a protective stop.
        let mut t = *arm.target_q();
        t[1] += 0.1;
        assert!(matches!(
            arm.servo_joints(&t, p),
            Err(ServoError::Fault(Fault::JointSpeedLimit { joint: 1, .. }))
        ));
        assert_eq!(arm.safety_mode(), safety_mode::PROTECTIVE_STOP);
        for _ in 0..100 {
            arm.step(0.008);
        }
        assert!(!arm.moving());
        let q = *arm.q();
        assert!(matches!(
            arm.servo_joints(&q, p),
            Err(ServoError::NotReady(NotReady::ProtectiveStop))
        ));
    }
}
