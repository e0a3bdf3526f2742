//! The pure half of the client: the per-cycle sample and command, the two recipes (names and
//! types for a register range) and [`ClientCodec`], which encodes and decodes one cycle
//! against them without sockets and without allocating.

use crate::RtdeError;
use crate::recipe::Recipe;
use crate::script::{self, RegisterRange, ScriptState};
use crate::types::FieldType;

/// One decoded state package.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotStateSample {
    /// Controller time, s since controller start.
    pub timestamp: f64,
    /// Joint positions, rad.
    pub actual_q: [f64; 6],
    /// Joint velocities, rad/s.
    pub actual_qd: [f64; 6],
    /// Measured TCP pose `[x, y, z, rx, ry, rz]`.
    pub actual_tcp_pose: [f64; 6],
    /// Target TCP pose.
    pub target_tcp_pose: [f64; 6],
    /// Robot mode (7 running).
    pub robot_mode: i32,
    /// Safety mode (1 normal, 3 protective stop).
    pub safety_mode: i32,
    /// Safety status bits (bit 2 protective stop, bit 7 emergency stop).
    pub safety_status_bits: u32,
    /// Runtime state (2 playing).
    pub runtime_state: u32,
    /// Robot status bits (bit 0 power on, bit 1 program running).
    pub robot_status_bits: u32,
    /// Speed scaling 0 … 1.
    pub speed_scaling: f64,
    /// What the servo program reports.
    pub script_state: ScriptState,
    /// Watchdog counter the program last saw.
    pub watchdog_echo: i32,
    /// Gripper opening, 0 closed … 1 open.
    pub gripper_opening: f64,
}

impl RobotStateSample {
    /// The controller reports a protective stop.
    pub fn protective_stopped(&self) -> bool {
        self.safety_mode == 3 || self.safety_status_bits & (1 << 2) != 0
    }
    /// A program is running (`runtime_state` playing).
    pub fn program_running(&self) -> bool {
        self.runtime_state == 2
    }
}

/// One cycle's command to the servo program.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoCommand {
    /// TCP target `[x, y, z, rx, ry, rz]`.
    pub target_tcp_pose: [f64; 6],
    /// Gripper opening 0 closed … 1 open; outside [0, 1] (or NaN) leaves the gripper as is.
    pub gripper: f64,
    /// Servo to the target (false: hold still).
    pub active: bool,
    /// Watchdog counter; change it every cycle.
    pub watchdog: i32,
}

/// Output names in recipe order for a register range.
pub fn output_names(range: RegisterRange) -> Vec<String> {
    let b = range.base();
    let mut v: Vec<String> = [
        "timestamp",
        "actual_q",
        "actual_qd",
        "actual_TCP_pose",
        "target_TCP_pose",
        "robot_mode",
        "safety_mode",
        "safety_status_bits",
        "runtime_state",
        "robot_status_bits",
        "speed_scaling",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.push(format!("output_int_register_{}", b + script::OUT_INT_STATE));
    v.push(format!(
        "output_int_register_{}",
        b + script::OUT_INT_WATCHDOG_ECHO
    ));
    v.push(format!(
        "output_double_register_{}",
        b + script::OUT_DOUBLE_GRIPPER
    ));
    v
}

/// Types the controller must answer for [`output_names`].
pub const OUTPUT_TYPES: [FieldType; 14] = {
    use FieldType::*;
    [
        Double, Vector6d, Vector6d, Vector6d, Vector6d, Int32, Int32, Uint32, Uint32, Uint32,
        Double, Int32, Int32, Double,
    ]
};

/// Input names in recipe order for a register range.
pub fn input_names(range: RegisterRange) -> Vec<String> {
    let b = range.base();
    let mut v = vec![
        format!("input_int_register_{}", b + script::IN_INT_COMMAND),
        format!("input_int_register_{}", b + script::IN_INT_WATCHDOG),
    ];
    for i in 0..6 {
        v.push(format!(
            "input_double_register_{}",
            b + script::IN_DOUBLE_TARGET + i
        ));
    }
    v.push(format!(
        "input_double_register_{}",
        b + script::IN_DOUBLE_GRIPPER
    ));
    v
}

/// Types the controller must answer for [`input_names`].
pub const INPUT_TYPES: [FieldType; 9] = {
    use FieldType::*;
    [
        Int32, Int32, Double, Double, Double, Double, Double, Double, Double,
    ]
};

/// The pure half of the client: the two recipes and the encode/decode of one cycle.
#[derive(Clone, Debug)]
pub struct ClientCodec {
    output: Recipe,
    input: Recipe,
}

impl ClientCodec {
    /// From the recipe ids the controller assigned (the types are this client's own).
    pub fn new(output_id: u8, input_id: u8) -> Self {
        Self {
            output: Recipe::new(output_id, &OUTPUT_TYPES).expect("fixed usable types"),
            input: Recipe::new(input_id, &INPUT_TYPES).expect("fixed usable types"),
        }
    }

    /// The output recipe.
    pub fn output_recipe(&self) -> &Recipe {
        &self.output
    }
    /// The input recipe.
    pub fn input_recipe(&self) -> &Recipe {
        &self.input
    }

    /// Decodes the fields of an output data package (after the recipe id byte) into `out`.
    pub fn decode_state(
        &self,
        payload: &[u8],
        out: &mut RobotStateSample,
    ) -> Result<(), RtdeError> {
        let mut r = self.output.reader(payload)?;
        out.timestamp = r.f64()?;
        out.actual_q = r.vec6()?;
        out.actual_qd = r.vec6()?;
        out.actual_tcp_pose = r.vec6()?;
        out.target_tcp_pose = r.vec6()?;
        out.robot_mode = r.i32()?;
        out.safety_mode = r.i32()?;
        out.safety_status_bits = r.u32()?;
        out.runtime_state = r.u32()?;
        out.robot_status_bits = r.u32()?;
        out.speed_scaling = r.f64()?;
        out.script_state = ScriptState::from_register(r.i32()?);
        out.watchdog_echo = r.i32()?;
        out.gripper_opening = r.f64()?;
        r.finish()
    }

    /// Decodes a whole output `U` package payload (recipe id first).
    pub fn decode_data_package(
        &self,
        payload: &[u8],
        out: &mut RobotStateSample,
    ) -> Result<(), RtdeError> {
        match payload.split_first() {
            Some((&id, rest)) if id == self.output.id => self.decode_state(rest, out),
            Some((&id, _)) => Err(RtdeError::UnknownRecipe(id)),
            None => Err(RtdeError::Truncated),
        }
    }

    /// Encodes a command as one input data package into `out`; returns its length.
    pub fn encode_command(&self, cmd: &ServoCommand, out: &mut [u8]) -> Result<usize, RtdeError> {
        if cmd.active && cmd.target_tcp_pose.iter().any(|x| !x.is_finite()) {
            return Err(RtdeError::InvalidCommand("non-finite TCP target"));
        }
        let gripper = if (0.0..=1.0).contains(&cmd.gripper) {
            cmd.gripper
        } else {
            -1.0
        };
        self.encode_raw(
            if cmd.active {
                script::COMMAND_SERVO
            } else {
                script::COMMAND_HOLD
            },
            cmd,
            gripper,
            out,
        )
    }

    /// Encodes the stop command (the program stops the arm and ends).
    pub fn encode_stop(&self, watchdog: i32, out: &mut [u8]) -> Result<usize, RtdeError> {
        let cmd = ServoCommand {
            watchdog,
            ..Default::default()
        };
        self.encode_raw(script::COMMAND_STOP, &cmd, -1.0, out)
    }

    fn encode_raw(
        &self,
        command: i32,
        cmd: &ServoCommand,
        gripper: f64,
        out: &mut [u8],
    ) -> Result<usize, RtdeError> {
        let mut w = self.input.writer(out)?;
        w.i32(command)?;
        w.i32(cmd.watchdog)?;
        let target = if cmd.target_tcp_pose.iter().all(|x| x.is_finite()) {
            cmd.target_tcp_pose
        } else {
            [0.0; 6]
        };
        w.vec6(&target)?;
        w.f64(gripper)?;
        Ok(w.finish())
    }
}
