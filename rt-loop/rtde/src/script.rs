//! The servo program (URScript) the client uploads on the script port, and its register map.
//!
//! The program reads the input registers every controller cycle and servos to the TCP target
//! (`get_inverse_kin` + `servoj`, `t` = 8 ms, lookahead and gain configurable). A watchdog stops
//! the arm and ends the program when the loop stops changing the counter register for
//! `watchdog_cycles` cycles. Register offsets below are relative to the range base
//! ([`RegisterRange::base`]).

/// The program's source with `{{…}}` placeholders, filled by [`ScriptParams::render`].
pub const SERVO_SCRIPT_TEMPLATE: &str = include_str!("servo.script");
/// The program's first line; the simulator recognises the program by it.
pub const SERVO_SCRIPT_SIGNATURE: &str = "def flowcorrect_servo():";

/// Input int register (offset): command, one of [`COMMAND_HOLD`], [`COMMAND_SERVO`], [`COMMAND_STOP`].
pub const IN_INT_COMMAND: u8 = 0;
/// Input int register (offset): watchdog counter; the loop changes it every cycle.
pub const IN_INT_WATCHDOG: u8 = 1;
/// Input double registers (offsets) 0..=5: the TCP target `[x, y, z, rx, ry, rz]`.
pub const IN_DOUBLE_TARGET: u8 = 0;
/// Input double register (offset): commanded gripper opening, 0 closed … 1 open.
pub const IN_DOUBLE_GRIPPER: u8 = 6;
/// Output int register (offset): [`ScriptState`] as an integer.
pub const OUT_INT_STATE: u8 = 0;
/// Output int register (offset): the watchdog counter the program last saw.
pub const OUT_INT_WATCHDOG_ECHO: u8 = 1;
/// Output double register (offset): gripper opening, 0 closed … 1 open.
pub const OUT_DOUBLE_GRIPPER: u8 = 0;

/// Command: hold still (the program stays ready).
pub const COMMAND_HOLD: i32 = 0;
/// Command: servo to the target in the target registers.
pub const COMMAND_SERVO: i32 = 1;
/// Command: stop the arm and end the program.
pub const COMMAND_STOP: i32 = 2;

/// Which half of the 48 general-purpose registers the client and program use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RegisterRange {
    /// Registers 0–23 (UR reserves them for fieldbus / PLC; many clients use them anyway).
    Lower,
    /// Registers 24–47, the range UR reserves for external RTDE clients.
    #[default]
    Upper,
}

impl RegisterRange {
    /// First register number of the range.
    pub fn base(self) -> u8 {
        match self {
            RegisterRange::Lower => 0,
            RegisterRange::Upper => 24,
        }
    }
}

/// What the program reports in [`OUT_INT_STATE`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ScriptState {
    /// Not running (never started, or ended by [`COMMAND_STOP`]).
    #[default]
    Stopped,
    /// Running and holding still: the handshake value.
    Ready,
    /// Running and servoing to the target.
    Servoing,
    /// Ended by its watchdog: the loop stopped writing.
    WatchdogStop,
    /// Ended with a protective stop: the target had no inverse-kinematics solution.
    Unreachable,
    /// A value the program never writes.
    Unknown(i32),
}

impl ScriptState {
    /// From the register value.
    pub fn from_register(v: i32) -> Self {
        match v {
            0 => ScriptState::Stopped,
            1 => ScriptState::Ready,
            2 => ScriptState::Servoing,
            3 => ScriptState::WatchdogStop,
            4 => ScriptState::Unreachable,
            x => ScriptState::Unknown(x),
        }
    }

    /// The register value.
    pub fn to_register(self) -> i32 {
        match self {
            ScriptState::Stopped => 0,
            ScriptState::Ready => 1,
            ScriptState::Servoing => 2,
            ScriptState::WatchdogStop => 3,
            ScriptState::Unreachable => 4,
            ScriptState::Unknown(x) => x,
        }
    }
}

/// The program's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptParams {
    /// Register range.
    pub registers: RegisterRange,
    /// servoj `t`, s (8 ms on a CB3).
    pub servo_t: f64,
    /// servoj `lookahead_time`, s (0.03–0.2).
    pub lookahead: f64,
    /// servoj `gain` (100–2000).
    pub gain: f64,
    /// Cycles without a counter change before the watchdog stops the arm.
    pub watchdog_cycles: u32,
}

impl Default for ScriptParams {
    fn default() -> Self {
        Self {
            registers: RegisterRange::Upper,
            servo_t: 0.008,
            lookahead: 0.1,
            gain: 300.0,
            watchdog_cycles: 12,
        }
    }
}

impl ScriptParams {
    /// Parameters clamped to the ranges servoj accepts.
    pub fn clamped(mut self) -> Self {
        self.lookahead = self.lookahead.clamp(0.03, 0.2);
        self.gain = self.gain.clamp(100.0, 2000.0);
        self.servo_t = self.servo_t.clamp(0.002, 0.1);
        self.watchdog_cycles = self.watchdog_cycles.max(1);
        self
    }

    /// The program text to upload.
    pub fn render(&self) -> String {
        let p = self.clamped();
        SERVO_SCRIPT_TEMPLATE
            .replace("{{REG}}", &p.registers.base().to_string())
            .replace("{{SERVO_T}}", &format!("{:.4}", p.servo_t))
            .replace("{{LOOKAHEAD}}", &format!("{:.4}", p.lookahead))
            .replace("{{GAIN}}", &format!("{:.1}", p.gain))
            .replace("{{WATCHDOG_CYCLES}}", &p.watchdog_cycles.to_string())
    }

    /// Recognises a rendered program and reads its parameters back (what a controller
    /// simulator does with an upload); `None` if `text` is not this program.
    pub fn parse_uploaded(text: &str) -> Option<Self> {
        let body = text.trim_start();
        if !body.starts_with(SERVO_SCRIPT_SIGNATURE) {
            return None;
        }
        let value = |name: &str| -> Option<f64> {
            body.lines().find_map(|l| {
                let (k, v) = l.trim().split_once('=')?;
                (k.trim() == name)
                    .then(|| v.trim().parse::<f64>().ok())
                    .flatten()
            })
        };
        let registers = match value("reg")? as i64 {
            0 => RegisterRange::Lower,
            24 => RegisterRange::Upper,
            _ => return None,
        };
        Some(Self {
            registers,
            servo_t: value("servo_t")?,
            lookahead: value("lookahead")?,
            gain: value("gain")?,
            watchdog_cycles: value("watchdog_cycles")? as u32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rendered_program_has_no_placeholders_and_parses_back() {
        let p = ScriptParams {
            registers: RegisterRange::Lower,
            lookahead: 0.05,
            gain: 800.0,
            ..Default::default()
        };
        let text = p.render();
        assert!(!text.contains("{{"), "placeholder left in the program");
        assert!(text.contains("read_input_integer_register(reg + 1)"));
        assert_eq!(ScriptParams::parse_uploaded(&text), Some(p));
        assert_eq!(ScriptParams::parse_uploaded("def other():\nend\n"), None);
    }

    #[test]
    fn program_blocks_are_balanced() {
        // Every `def`, `thread`, `while`, `if` opens a block that one `end` closes.
        let text = ScriptParams::default().render();
        let mut depth = 0i32;
        for l in text.lines().map(str::trim) {
            let first = l.split_whitespace().next().unwrap_or("");
            if ["def", "thread", "while", "if"].contains(&first) {
                depth += 1;
            }
            if first == "end" {
                depth -= 1;
            }
            assert!(depth >= 0);
        }
        assert_eq!(depth, 0);
    }
}
