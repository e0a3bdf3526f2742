//! The programs the simulated controller runs, emulated cycle by cycle: `ur-rtde`'s control
//! script (`def rtde_control():`, its register handshake and servo commands) and this project's
//! servo program (`def flowcorrect_servo():`).

use rtde::script::{self as servo, ScriptParams, ScriptState};

use super::arm::{Arm, Fault, ServoError, ServoParams};
use super::registers::Registers;

/// What happened in a program cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgramStatus {
    /// Still running.
    Running,
    /// Ended normally (stop command).
    Ended,
    /// Ended by a runtime error or a protective stop; the message says why.
    Failed(&'static str),
}

/// `ur-rtde` command ids the emulation understands.
pub mod ur_rtde_cmd {
    /// No command (idle).
    pub const NO_CMD: i32 = 0;
    /// servoJ.
    pub const SERVOJ: i32 = 11;
    /// servoStop.
    pub const SERVO_STOP: i32 = 16;
    /// servoL.
    pub const SERVOL: i32 = 24;
    /// setWatchdog.
    pub const SET_WATCHDOG: i32 = 35;
    /// stopScript.
    pub const STOP_SCRIPT: i32 = 255;
}

/// `ur-rtde`'s control script.
#[derive(Clone, Debug)]
pub struct UrRtdeProgram {
    offset: usize,
    executing: bool,
    servo: Option<([f64; 6], ServoParams)>,
    watchdog_period_ns: Option<u64>,
    started: bool,
}

/// The signature of `ur-rtde`'s control script.
pub const UR_RTDE_SIGNATURE: &str = "def rtde_control():";

impl UrRtdeProgram {
    /// Recognises the upload and reads its register offset (`reg_offset_int = 0 | 24`).
    pub fn parse(text: &str) -> Option<Self> {
        if !text.contains(UR_RTDE_SIGNATURE) {
            return None;
        }
        // `ur-rtde` injects the offset right after the comment that ends the line
        // (`global reg_offset_int = # int register offset\n24…`): read the number after `=`,
        // or at the start of the next line.
        let lines: Vec<&str> = text.lines().collect();
        let leading_number = |s: &str| -> Option<usize> {
            let digits: String = s
                .trim_start()
                .chars()
                .take_while(char::is_ascii_digit)
                .collect();
            digits.parse().ok()
        };
        let offset = lines
            .iter()
            .enumerate()
            .find_map(|(i, l)| {
                let rest = l.trim().strip_prefix("global")?.trim();
                let (k, v) = rest.split_once('=')?;
                if k.trim() != "reg_offset_int" {
                    return None;
                }
                leading_number(v).or_else(|| lines.get(i + 1).and_then(|n| leading_number(n)))
            })
            .unwrap_or(0);
        if offset != 0 && offset != 24 {
            return None;
        }
        Some(Self {
            offset,
            executing: false,
            servo: None,
            watchdog_period_ns: None,
            started: false,
        })
    }

    fn di(&self, r: &Registers, i: usize) -> f64 {
        r.input_double[self.offset + i]
    }

    fn six(&self, r: &Registers) -> [f64; 6] {
        std::array::from_fn(|i| self.di(r, i))
    }

    fn servo_params(&self, r: &Registers) -> ServoParams {
        ServoParams {
            t: self.di(r, 8),
            lookahead: self.di(r, 9),
            gain: self.di(r, 10),
        }
    }

    fn step(&mut self, r: &mut Registers, arm: &mut Arm, now_ns: u64) -> ProgramStatus {
        let o = self.offset;
        if !self.started {
            self.started = true;
            r.output_int[o] = 1;
        }
        if let Some(period) = self.watchdog_period_ns
            && now_ns.saturating_sub(r.input_int_written_ns[o]) > period
        {
            arm.stop(4.0);
            return ProgramStatus::Failed(
                "RTDE watchdog: no input update in time, program stopped",
            );
        }
        let cmd = r.input_int[o];
        if cmd == ur_rtde_cmd::SERVOJ || cmd == ur_rtde_cmd::SERVOL {
            let p = self.servo_params(r);
            let target = self.six(r);
            let q = if cmd == ur_rtde_cmd::SERVOJ {
                Some(target)
            } else {
                super::kinematics::inverse_near(&target, arm.q())
            };
            match q {
                Some(q) => self.servo = Some((q, p)),
                None => {
                    arm.stop(4.0);
                    return ProgramStatus::Failed(
                        "get_inverse_kin: no solution for the servoL target",
                    );
                }
            }
            r.output_int[o] = 1;
        } else if cmd == ur_rtde_cmd::NO_CMD {
            self.executing = false;
            r.output_int[o] = 1;
        } else if !self.executing {
            self.executing = true;
            match cmd {
                ur_rtde_cmd::SERVO_STOP => {
                    self.servo = None;
                    arm.stop(self.di(r, 0));
                }
                ur_rtde_cmd::SET_WATCHDOG => {
                    let f = self.di(r, 0);
                    self.watchdog_period_ns = (f > 0.0).then(|| (1e9 / f) as u64);
                    r.input_int_written_ns[o] = now_ns;
                }
                ur_rtde_cmd::STOP_SCRIPT => {
                    self.servo = None;
                    arm.stop(4.0);
                    return ProgramStatus::Ended;
                }
                _ => {
                    arm.stop(4.0);
                    return ProgramStatus::Failed(
                        "control script command not emulated by the simulator",
                    );
                }
            }
            r.output_int[o] = 2;
        }
        // The script's servo thread: servoj on the latest target every cycle.
        if let Some((q, p)) = self.servo {
            match arm.servo_joints(&q, p) {
                Ok(()) => {}
                Err(ServoError::Fault(_)) => {
                    return ProgramStatus::Failed("protective stop during servoj");
                }
                Err(ServoError::NotReady(_)) => {
                    return ProgramStatus::Failed("servoj: robot cannot move");
                }
            }
        }
        ProgramStatus::Running
    }
}

/// This project's servo program (see `rtde::script`).
#[derive(Clone, Debug)]
pub struct ServoProgram {
    params: ScriptParams,
    last_counter: i32,
    stale: u32,
    servoing: bool,
    started: bool,
}

impl ServoProgram {
    /// Recognises the upload.
    pub fn parse(text: &str) -> Option<Self> {
        ScriptParams::parse_uploaded(text).map(|params| Self {
            params: params.clamped(),
            last_counter: 0,
            stale: 0,
            servoing: false,
            started: false,
        })
    }

    /// The parameters read from the upload.
    pub fn params(&self) -> &ScriptParams {
        &self.params
    }

    fn step(&mut self, r: &mut Registers, arm: &mut Arm) -> ProgramStatus {
        let b = self.params.registers.base() as usize;
        let state = |r: &mut Registers, s: ScriptState| {
            r.output_int[b + servo::OUT_INT_STATE as usize] = s.to_register()
        };
        if !self.started {
            self.started = true;
            self.last_counter = r.input_int[b + servo::IN_INT_WATCHDOG as usize];
            r.output_int[b + servo::OUT_INT_WATCHDOG_ECHO as usize] = self.last_counter;
            state(r, ScriptState::Ready);
        }
        let cmd = r.input_int[b + servo::IN_INT_COMMAND as usize];
        let counter = r.input_int[b + servo::IN_INT_WATCHDOG as usize];
        if counter == self.last_counter {
            self.stale += 1;
        } else {
            self.stale = 0;
            self.last_counter = counter;
        }
        r.output_int[b + servo::OUT_INT_WATCHDOG_ECHO as usize] = counter;
        let g = r.input_double[b + servo::IN_DOUBLE_GRIPPER as usize];
        if (0.0..=1.0).contains(&g) {
            arm.set_gripper_target(g);
        }
        r.output_double[b + servo::OUT_DOUBLE_GRIPPER as usize] = arm.gripper_opening();
        if self.stale > self.params.watchdog_cycles {
            state(r, ScriptState::WatchdogStop);
            arm.stop(4.0);
            return ProgramStatus::Failed("servo program watchdog: the loop stopped writing");
        }
        if cmd == servo::COMMAND_STOP {
            state(r, ScriptState::Stopped);
            arm.stop(4.0);
            return ProgramStatus::Ended;
        }
        if cmd == servo::COMMAND_SERVO {
            let t = b + servo::IN_DOUBLE_TARGET as usize;
            let target: [f64; 6] = std::array::from_fn(|i| r.input_double[t + i]);
            let p = ServoParams {
                t: self.params.servo_t,
                lookahead: self.params.lookahead,
                gain: self.params.gain,
            };
            let Some(q) = super::kinematics::inverse_near(&target, arm.q()) else {
                state(r, ScriptState::Unreachable);
                arm.protective_stop(Fault::Requested);
                return ProgramStatus::Failed(
                    "servo target has no inverse-kinematics solution: protective stop",
                );
            };
            state(r, ScriptState::Servoing);
            self.servoing = true;
            match arm.servo_joints(&q, p) {
                Ok(()) => {}
                Err(ServoError::Fault(_)) => {
                    return ProgramStatus::Failed("protective stop during servoj");
                }
                Err(ServoError::NotReady(_)) => {
                    return ProgramStatus::Failed("servoj: robot cannot move");
                }
            }
        } else {
            if self.servoing {
                arm.stop(4.0);
                self.servoing = false;
            }
            state(r, ScriptState::Ready);
        }
        ProgramStatus::Running
    }
}

/// A program the simulator runs.
#[derive(Clone, Debug)]
pub enum Program {
    /// `ur-rtde`'s control script.
    UrRtde(UrRtdeProgram),
    /// This project's servo program.
    Servo(ServoProgram),
}

impl Program {
    /// Recognises an uploaded script; `None` for a program the simulator cannot emulate.
    pub fn parse(text: &str) -> Option<Self> {
        if let Some(p) = ServoProgram::parse(text) {
            return Some(Program::Servo(p));
        }
        UrRtdeProgram::parse(text).map(Program::UrRtde)
    }

    /// One controller cycle.
    pub fn step(&mut self, r: &mut Registers, arm: &mut Arm, now_ns: u64) -> ProgramStatus {
        match self {
            Program::UrRtde(p) => p.step(r, arm, now_ns),
            Program::Servo(p) => p.step(r, arm),
        }
    }

    /// A short name for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Program::UrRtde(_) => "rtde_control",
            Program::Servo(_) => "flowcorrect_servo",
        }
    }
}
