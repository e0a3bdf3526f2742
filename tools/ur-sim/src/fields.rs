//! The RTDE field names a CB3 (3.15) controller knows, their types, and how the simulator
//! fills outputs from and applies inputs to its state. Known fields the simulator does not
//! model (currents, temperatures, voltages) report constant plausible values.

use rtde::{FieldType, Value};

use super::registers::REGISTERS;
use super::sim::UrSim;

/// An output field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OutputField {
    /// `timestamp`.
    Timestamp,
    /// `target_q`.
    TargetQ,
    /// `target_qd`.
    TargetQd,
    /// `actual_q`.
    ActualQ,
    /// `actual_qd`.
    ActualQd,
    /// `actual_TCP_pose`.
    ActualTcpPose,
    /// `target_TCP_pose`.
    TargetTcpPose,
    /// `robot_mode`.
    RobotMode,
    /// `joint_mode` (all 253: running).
    JointMode,
    /// `safety_mode`.
    SafetyMode,
    /// `safety_status` (same values as `safety_mode`).
    SafetyStatus,
    /// `runtime_state`.
    RuntimeState,
    /// `robot_status_bits`.
    RobotStatusBits,
    /// `safety_status_bits`.
    SafetyStatusBits,
    /// `speed_scaling` / `target_speed_fraction`.
    SpeedScaling,
    /// `actual_digital_output_bits`.
    DigitalOutputBits,
    /// `output_int_register_N`.
    OutputInt(usize),
    /// `output_double_register_N`.
    OutputDouble(usize),
    /// `output_bit_register_N` (64–127).
    OutputBit(usize),
    /// `input_int_register_N` read back.
    InputInt(usize),
    /// `input_double_register_N` read back.
    InputDouble(usize),
    /// `input_bit_register_N` read back.
    InputBit(usize),
    /// A known field reported as a constant.
    Constant(Value),
}

fn register(name: &str, prefix: &str) -> Option<usize> {
    let n: usize = name.strip_prefix(prefix)?.parse().ok()?;
    (n < REGISTERS).then_some(n)
}

fn bit(name: &str, prefix: &str) -> Option<usize> {
    let n: usize = name.strip_prefix(prefix)?.parse().ok()?;
    (64..128).contains(&n).then_some(n - 64)
}

impl OutputField {
    /// The field for a name; `None` answers `NOT_FOUND`.
    pub fn lookup(name: &str) -> Option<Self> {
        use OutputField::*;
        let c = |v| Some(Constant(v));
        match name {
            "timestamp" => return Some(Timestamp),
            "target_q" => return Some(TargetQ),
            "target_qd" => return Some(TargetQd),
            "actual_q" => return Some(ActualQ),
            "actual_qd" => return Some(ActualQd),
            "actual_TCP_pose" => return Some(ActualTcpPose),
            "target_TCP_pose" => return Some(TargetTcpPose),
            "robot_mode" => return Some(RobotMode),
            "joint_mode" => return Some(JointMode),
            "safety_mode" => return Some(SafetyMode),
            "safety_status" => return Some(SafetyStatus),
            "runtime_state" => return Some(RuntimeState),
            "robot_status_bits" => return Some(RobotStatusBits),
            "safety_status_bits" => return Some(SafetyStatusBits),
            "speed_scaling" | "target_speed_fraction" => return Some(SpeedScaling),
            "actual_digital_output_bits" => return Some(DigitalOutputBits),
            "target_qdd"
            | "target_current"
            | "target_moment"
            | "actual_current"
            | "joint_control_output"
            | "actual_TCP_speed"
            | "actual_TCP_force"
            | "target_TCP_speed"
            | "actual_joint_voltage"
            | "payload_inertia" => return c(Value::Vector6d([0.0; 6])),
            "joint_temperatures" => return c(Value::Vector6d([31.0; 6])),
            "actual_tool_accelerometer" => return c(Value::Vector3d([0.0, 0.0, 9.81])),
            "elbow_position" | "elbow_velocity" | "payload_cog" => {
                return c(Value::Vector3d([0.0; 3]));
            }
            "actual_execution_time" => return c(Value::Double(0.6)),
            "actual_momentum"
            | "actual_robot_current"
            | "io_current"
            | "tool_output_current"
            | "tcp_force_scalar"
            | "standard_analog_input0"
            | "standard_analog_input1"
            | "standard_analog_output0"
            | "standard_analog_output1"
            | "tool_analog_input0"
            | "tool_analog_input1"
            | "payload" => return c(Value::Double(0.0)),
            "actual_main_voltage" | "actual_robot_voltage" => return c(Value::Double(48.0)),
            "tool_temperature" => return c(Value::Double(33.0)),
            "actual_digital_input_bits" => return c(Value::Uint64(0)),
            "analog_io_types"
            | "tool_mode"
            | "tool_analog_input_types"
            | "script_control_line"
            | "output_bit_registers0_to_31"
            | "output_bit_registers32_to_63"
            | "input_bit_registers0_to_31"
            | "input_bit_registers32_to_63"
            | "euromap67_input_bits"
            | "euromap67_output_bits" => return c(Value::Uint32(0)),
            "tool_output_voltage" => return c(Value::Int32(24)),
            _ => {}
        }
        register(name, "output_int_register_")
            .map(OutputInt)
            .or_else(|| register(name, "output_double_register_").map(OutputDouble))
            .or_else(|| bit(name, "output_bit_register_").map(OutputBit))
            .or_else(|| register(name, "input_int_register_").map(InputInt))
            .or_else(|| register(name, "input_double_register_").map(InputDouble))
            .or_else(|| bit(name, "input_bit_register_").map(InputBit))
    }

    /// The field's type.
    pub fn field_type(&self) -> FieldType {
        use OutputField::*;
        match self {
            Timestamp | SpeedScaling | OutputDouble(_) | InputDouble(_) => FieldType::Double,
            TargetQ | TargetQd | ActualQ | ActualQd | ActualTcpPose | TargetTcpPose => {
                FieldType::Vector6d
            }
            RobotMode | SafetyMode | SafetyStatus | OutputInt(_) | InputInt(_) => FieldType::Int32,
            JointMode => FieldType::Vector6Int32,
            RuntimeState | RobotStatusBits | SafetyStatusBits => FieldType::Uint32,
            DigitalOutputBits => FieldType::Uint64,
            OutputBit(_) | InputBit(_) => FieldType::Bool,
            Constant(v) => v.field_type(),
        }
    }

    /// The field's current value.
    pub fn read(&self, sim: &UrSim) -> Value {
        use OutputField::*;
        let r = &sim.registers;
        match *self {
            Timestamp => Value::Double(sim.timestamp()),
            TargetQ => Value::Vector6d(*sim.arm.target_q()),
            TargetQd => Value::Vector6d(*sim.arm.target_qd()),
            ActualQ => Value::Vector6d(*sim.arm.q()),
            ActualQd => Value::Vector6d(*sim.arm.qd()),
            ActualTcpPose => Value::Vector6d(sim.arm.tcp_pose()),
            TargetTcpPose => Value::Vector6d(sim.arm.target_tcp_pose()),
            RobotMode => Value::Int32(sim.arm.robot_mode()),
            JointMode => Value::Vector6Int32([253; 6]),
            SafetyMode | SafetyStatus => Value::Int32(sim.arm.safety_mode()),
            RuntimeState => Value::Uint32(sim.runtime_state()),
            RobotStatusBits => Value::Uint32(sim.robot_status_bits()),
            SafetyStatusBits => Value::Uint32(sim.safety_status_bits()),
            SpeedScaling => Value::Double(r.speed_slider),
            DigitalOutputBits => Value::Uint64(
                (r.standard_digital_out as u64)
                    | ((r.configurable_digital_out as u64) << 8)
                    | ((r.tool_digital_out as u64) << 16),
            ),
            OutputInt(n) => Value::Int32(r.output_int[n]),
            OutputDouble(n) => Value::Double(r.output_double[n]),
            OutputBit(n) => Value::Bool((r.output_bits >> n) & 1 != 0),
            InputInt(n) => Value::Int32(r.input_int[n]),
            InputDouble(n) => Value::Double(r.input_double[n]),
            InputBit(n) => Value::Bool((r.input_bits >> n) & 1 != 0),
            Constant(v) => v,
        }
    }
}

/// An input field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InputField {
    /// `input_int_register_N`.
    Int(usize),
    /// `input_double_register_N`.
    Double(usize),
    /// `input_bit_register_N` (64–127).
    Bit(usize),
    /// `speed_slider_mask`.
    SpeedSliderMask,
    /// `speed_slider_fraction`.
    SpeedSliderFraction,
    /// `standard_digital_output_mask`.
    StandardDigitalMask,
    /// `standard_digital_output`.
    StandardDigital,
    /// `configurable_digital_output_mask`.
    ConfigurableDigitalMask,
    /// `configurable_digital_output`.
    ConfigurableDigital,
    /// `tool_digital_output_mask`.
    ToolDigitalMask,
    /// `tool_digital_output`.
    ToolDigital,
    /// `standard_analog_output_mask`.
    AnalogMask,
    /// `standard_analog_output_type`.
    AnalogType,
    /// `standard_analog_output_0`.
    Analog0,
    /// `standard_analog_output_1`.
    Analog1,
    /// `external_force_torque`.
    ExternalForceTorque,
    /// `input_bit_registers0_to_31` / `input_bit_registers32_to_63`.
    BitRegisterWord(u8),
}

impl InputField {
    /// The field for a name; `None` answers `NOT_FOUND`.
    pub fn lookup(name: &str) -> Option<Self> {
        use InputField::*;
        Some(match name {
            "speed_slider_mask" => SpeedSliderMask,
            "speed_slider_fraction" => SpeedSliderFraction,
            "standard_digital_output_mask" => StandardDigitalMask,
            "standard_digital_output" => StandardDigital,
            "configurable_digital_output_mask" => ConfigurableDigitalMask,
            "configurable_digital_output" => ConfigurableDigital,
            "tool_digital_output_mask" => ToolDigitalMask,
            "tool_digital_output" => ToolDigital,
            "standard_analog_output_mask" => AnalogMask,
            "standard_analog_output_type" => AnalogType,
            "standard_analog_output_0" => Analog0,
            "standard_analog_output_1" => Analog1,
            "external_force_torque" => ExternalForceTorque,
            "input_bit_registers0_to_31" => BitRegisterWord(0),
            "input_bit_registers32_to_63" => BitRegisterWord(1),
            _ => {
                return register(name, "input_int_register_")
                    .map(Int)
                    .or_else(|| register(name, "input_double_register_").map(Double))
                    .or_else(|| bit(name, "input_bit_register_").map(Bit));
            }
        })
    }

    /// The field's type.
    pub fn field_type(&self) -> FieldType {
        use InputField::*;
        match self {
            Int(_) => FieldType::Int32,
            Double(_) | SpeedSliderFraction | Analog0 | Analog1 => FieldType::Double,
            Bit(_) => FieldType::Bool,
            SpeedSliderMask | BitRegisterWord(_) => FieldType::Uint32,
            StandardDigitalMask
            | StandardDigital
            | ConfigurableDigitalMask
            | ConfigurableDigital
            | ToolDigitalMask
            | ToolDigital
            | AnalogMask
            | AnalogType => FieldType::Uint8,
            ExternalForceTorque => FieldType::Vector6d,
        }
    }
}

/// Applies one decoded input package (fields and values in recipe order) at `now_ns`.
pub fn apply_inputs(sim: &mut UrSim, fields: &[InputField], values: &[Value], now_ns: u64) {
    let r = &mut sim.registers;
    let (mut std_mask, mut conf_mask, mut tool_mask, mut slider_mask) = (0u8, 0u8, 0u8, 0u32);
    let (mut std_v, mut conf_v, mut tool_v, mut slider) = (None, None, None, None);
    for (f, v) in fields.iter().zip(values) {
        match (*f, *v) {
            (InputField::Int(n), Value::Int32(x)) => r.write_input_int(n, x, now_ns),
            (InputField::Double(n), Value::Double(x)) => r.input_double[n] = x,
            (InputField::Bit(n), Value::Bool(b)) => {
                r.input_bits = (r.input_bits & !(1 << n)) | ((b as u64) << n);
            }
            (InputField::BitRegisterWord(w), Value::Uint32(x)) => {
                let shift = 32 * w as u64;
                r.input_bits = (r.input_bits & !(0xffff_ffffu64 << shift)) | ((x as u64) << shift);
            }
            (InputField::StandardDigitalMask, Value::Uint8(m)) => std_mask = m,
            (InputField::StandardDigital, Value::Uint8(x)) => std_v = Some(x),
            (InputField::ConfigurableDigitalMask, Value::Uint8(m)) => conf_mask = m,
            (InputField::ConfigurableDigital, Value::Uint8(x)) => conf_v = Some(x),
            (InputField::ToolDigitalMask, Value::Uint8(m)) => tool_mask = m,
            (InputField::ToolDigital, Value::Uint8(x)) => tool_v = Some(x),
            (InputField::SpeedSliderMask, Value::Uint32(m)) => slider_mask = m,
            (InputField::SpeedSliderFraction, Value::Double(x)) => slider = Some(x),
            (InputField::Analog0, Value::Double(x)) => r.standard_analog_out[0] = x,
            (InputField::Analog1, Value::Double(x)) => r.standard_analog_out[1] = x,
            _ => {}
        }
    }
    let merge = |old: u8, mask: u8, v: Option<u8>| v.map_or(old, |v| (old & !mask) | (v & mask));
    r.standard_digital_out = merge(r.standard_digital_out, std_mask, std_v);
    r.configurable_digital_out = merge(r.configurable_digital_out, conf_mask, conf_v);
    r.tool_digital_out = merge(r.tool_digital_out, tool_mask, tool_v);
    if let Some(s) = slider
        && slider_mask & 1 != 0
        && s.is_finite()
    {
        r.speed_slider = s.clamp(0.0, 1.0);
    }
}
