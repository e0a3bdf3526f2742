//! The controller's RTDE-visible registers and I/O: 48 int and 48 double registers each way,
//! bit registers 64–127, digital outputs, with the time of each input register's last write
//! (for `rtde_set_watchdog`).

/// General-purpose registers each way.
pub const REGISTERS: usize = 48;

/// Registers and I/O.
#[derive(Clone, Debug)]
pub struct Registers {
    /// `input_int_register_N`.
    pub input_int: [i32; REGISTERS],
    /// `input_double_register_N`.
    pub input_double: [f64; REGISTERS],
    /// Time (ns) of the last write to each `input_int_register_N`.
    pub input_int_written_ns: [u64; REGISTERS],
    /// `input_bit_register_64..127` as bits 0..63.
    pub input_bits: u64,
    /// `output_int_register_N`.
    pub output_int: [i32; REGISTERS],
    /// `output_double_register_N`.
    pub output_double: [f64; REGISTERS],
    /// `output_bit_register_64..127` as bits 0..63.
    pub output_bits: u64,
    /// Standard digital outputs 0–7.
    pub standard_digital_out: u8,
    /// Configurable digital outputs 0–7.
    pub configurable_digital_out: u8,
    /// Tool digital outputs 0–1.
    pub tool_digital_out: u8,
    /// Standard analog outputs.
    pub standard_analog_out: [f64; 2],
    /// Speed slider fraction 0 … 1.
    pub speed_slider: f64,
}

impl Default for Registers {
    fn default() -> Self {
        Self {
            input_int: [0; REGISTERS],
            input_double: [0.0; REGISTERS],
            input_int_written_ns: [0; REGISTERS],
            input_bits: 0,
            output_int: [0; REGISTERS],
            output_double: [0.0; REGISTERS],
            output_bits: 0,
            standard_digital_out: 0,
            configurable_digital_out: 0,
            tool_digital_out: 0,
            standard_analog_out: [0.0; 2],
            speed_slider: 1.0,
        }
    }
}

impl Registers {
    /// Writes `input_int_register_n` at time `now_ns`.
    pub fn write_input_int(&mut self, n: usize, v: i32, now_ns: u64) {
        if n < REGISTERS {
            self.input_int[n] = v;
            self.input_int_written_ns[n] = now_ns;
        }
    }
}
