//! The whole simulated controller as one sans-IO struct: arm, registers, the running program,
//! runtime state and the controller clock. [`UrSim::step`] takes the time from the caller, so
//! the same code runs in real time behind the socket servers or hundreds of times faster than
//! real time inside an evaluation (deterministic for a given sequence of `now_ns`).

use std::collections::VecDeque;

use rtde::ControllerVersion;

use super::arm::{Arm, ArmConfig};
use super::program::{Program, ProgramStatus};
use super::registers::Registers;

/// Controller cycle (125 Hz on a CB3), ns.
pub const CYCLE_NS: u64 = 8_000_000;

/// `runtime_state` values.
pub mod runtime_state {
    /// Stopped.
    pub const STOPPED: u32 = 1;
    /// Playing.
    pub const PLAYING: u32 = 2;
}

/// Controller configuration.
#[derive(Clone, Debug)]
pub struct SimConfig {
    /// The arm.
    pub arm: ArmConfig,
    /// What `v` answers (3.15.x: a CB3).
    pub version: ControllerVersion,
    /// Seconds after a protective stop before it may be unlocked (5 on a real controller).
    pub protective_unlock_delay_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            arm: ArmConfig::default(),
            version: ControllerVersion {
                major: 3,
                minor: 15,
                bugfix: 7,
                build: 106331,
            },
            protective_unlock_delay_s: 5.0,
        }
    }
}

/// A message the controller logs (sent to RTDE clients as `M`).
#[derive(Clone, Debug, PartialEq)]
pub struct LogMessage {
    /// Level: 0 exception, 1 error, 2 warning, 3 info.
    pub level: u8,
    /// Text.
    pub text: String,
}

/// Why a program could not start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum StartError {
    /// The upload is not a program this simulator can emulate.
    #[error("program not recognised (the simulator emulates rtde_control and flowcorrect_servo)")]
    Unrecognised,
    /// The arm is not running or is protectively stopped.
    #[error("robot is not ready to run a program")]
    RobotNotReady,
    /// No program was ever loaded (dashboard `play`).
    #[error("no program loaded")]
    NoProgram,
}

/// The simulated controller.
#[derive(Clone, Debug)]
pub struct UrSim {
    cfg: SimConfig,
    /// The arm.
    pub arm: Arm,
    /// Registers and I/O.
    pub registers: Registers,
    program: Option<Program>,
    loaded: Option<Program>,
    start_ns: u64,
    next_cycle_ns: u64,
    cycles: u64,
    protective_since_ns: Option<u64>,
    log: VecDeque<LogMessage>,
}

impl UrSim {
    /// A controller booted at `now_ns`.
    pub fn new(cfg: SimConfig, now_ns: u64) -> Self {
        Self {
            arm: Arm::new(cfg.arm.clone()),
            registers: Registers::default(),
            program: None,
            loaded: None,
            start_ns: now_ns,
            next_cycle_ns: now_ns + CYCLE_NS,
            cycles: 0,
            protective_since_ns: None,
            log: VecDeque::new(),
            cfg,
        }
    }

    /// Runs every controller cycle due up to `now_ns`; returns how many ran.
    pub fn step(&mut self, now_ns: u64) -> u32 {
        let mut n = 0;
        while self.next_cycle_ns <= now_ns {
            self.cycle();
            n += 1;
        }
        n
    }

    /// Runs exactly one controller cycle (8 ms of controller time).
    pub fn cycle(&mut self) {
        let now = self.next_cycle_ns;
        if let Some(p) = self.program.as_mut() {
            match p.step(&mut self.registers, &mut self.arm, now) {
                ProgramStatus::Running => {}
                ProgramStatus::Ended => {
                    self.program = None;
                    self.push_log(3, "program ended".into());
                }
                ProgramStatus::Failed(why) => {
                    self.program = None;
                    self.push_log(1, why.into());
                }
            }
        }
        let was_stopped = self.protective_since_ns.is_some();
        self.arm.step(CYCLE_NS as f64 * 1e-9);
        if self.arm.safety_mode() == super::arm::safety_mode::PROTECTIVE_STOP {
            if !was_stopped {
                self.protective_since_ns = Some(now);
                self.program = None;
                self.push_log(1, format!("protective stop: {:?}", self.arm.fault()));
            }
        } else {
            self.protective_since_ns = None;
        }
        self.cycles += 1;
        self.next_cycle_ns += CYCLE_NS;
    }

    fn push_log(&mut self, level: u8, text: String) {
        if self.log.len() >= 64 {
            self.log.pop_front();
        }
        self.log.push_back(LogMessage { level, text });
    }

    /// Takes the oldest logged message.
    pub fn pop_log(&mut self) -> Option<LogMessage> {
        self.log.pop_front()
    }

    /// Loads and starts an uploaded script, replacing a running one.
    pub fn load_script(&mut self, text: &str) -> Result<(), StartError> {
        let Some(p) = Program::parse(text) else {
            self.push_log(1, "uploaded script not recognised".into());
            return Err(StartError::Unrecognised);
        };
        self.loaded = Some(p.clone());
        self.start(p)
    }

    fn start(&mut self, p: Program) -> Result<(), StartError> {
        if self.arm.ready().is_err() {
            self.push_log(
                1,
                format!("{}: robot not ready, program not started", p.name()),
            );
            return Err(StartError::RobotNotReady);
        }
        self.push_log(3, format!("{} started", p.name()));
        self.program = Some(p);
        Ok(())
    }

    /// Dashboard `play`: restarts the last loaded program.
    pub fn play(&mut self) -> Result<(), StartError> {
        let p = self.loaded.clone().ok_or(StartError::NoProgram)?;
        self.start(p)
    }

    /// Dashboard `stop`: ends the program and stops the arm.
    pub fn stop_program(&mut self) -> bool {
        self.arm.stop(4.0);
        self.program.take().is_some()
    }

    /// A protective stop from outside the program (a safety input; `sim protective stop` on the
    /// dashboard): the arm brakes and the program ends at the next cycle.
    pub fn trigger_protective_stop(&mut self) {
        self.arm.protective_stop(super::arm::Fault::Requested);
    }

    /// The emergency-stop button (`sim emergency stop` on the dashboard): the program ends and
    /// the arm brakes to rest.
    pub fn press_emergency_stop(&mut self) {
        self.arm.emergency_stop();
        if self.program.take().is_some() {
            self.push_log(1, "emergency stop: program stopped".into());
        }
    }

    /// Dashboard `unlock protective stop`: allowed `protective_unlock_delay_s` after the stop.
    pub fn unlock_protective_stop(&mut self) -> bool {
        match self.protective_since_ns {
            Some(t) if (self.now_ns() - t) as f64 * 1e-9 >= self.cfg.protective_unlock_delay_s => {
                self.arm.unlock_protective_stop();
                self.protective_since_ns = None;
                true
            }
            _ => false,
        }
    }

    /// Whether a program runs.
    pub fn program_running(&self) -> bool {
        self.program.is_some()
    }
    /// The running program.
    pub fn program(&self) -> Option<&Program> {
        self.program.as_ref()
    }
    /// `runtime_state`.
    pub fn runtime_state(&self) -> u32 {
        if self.program.is_some() {
            runtime_state::PLAYING
        } else {
            runtime_state::STOPPED
        }
    }
    /// `robot_status_bits`: bit 0 power on, bit 1 program running.
    pub fn robot_status_bits(&self) -> u32 {
        let powered = self.arm.robot_mode() >= super::arm::robot_mode::IDLE;
        (powered as u32) | ((self.program.is_some() as u32) << 1)
    }
    /// `safety_status_bits`: bit 0 normal, bit 2 protective stop.
    pub fn safety_status_bits(&self) -> u32 {
        if self.arm.safety_mode() == super::arm::safety_mode::PROTECTIVE_STOP {
            1 << 2
        } else {
            1
        }
    }
    /// Controller time of the last cycle, ns.
    pub fn now_ns(&self) -> u64 {
        self.next_cycle_ns - CYCLE_NS
    }
    /// `timestamp`: seconds since the controller started.
    pub fn timestamp(&self) -> f64 {
        self.cycles as f64 * CYCLE_NS as f64 * 1e-9
    }
    /// Cycles run since start.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }
    /// Time of the controller's start, ns.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }
    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
}
