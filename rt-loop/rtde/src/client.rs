//! The RTDE client the 125 Hz loop runs on.
//!
//! [`RtdeClient::connect`] does the blocking set-up: connect, negotiate protocol v2, read the
//! controller version, set up the output recipe (at 125 Hz) and the input recipe, start, upload
//! the servo program on the script port and wait for its handshake. Then, every cycle,
//! [`RtdeClient::receive`] (blocking) or [`RtdeClient::try_receive`] (not waiting, for a loop that
//! paces itself) decodes the newest state package into a [`RobotStateSample`] and
//! [`RtdeClient::send`] writes a [`ServoCommand`]; neither allocates. The pure encode/decode
//! half is [`ClientCodec`], usable without sockets.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use super::RtdeError;
use super::messages::{ControllerVersion, PROTOCOL_VERSION, Reply, encode};
use super::recipe::Recipe;
use super::script::{self, RegisterRange, ScriptParams, ScriptState};
use super::types::FieldType;
use super::wire::{Framer, MAX_PACKAGE_LEN, PackageType};

/// A set-up request's reply is due within this many read timeouts.
const SETUP_REPLY_PERIODS: u32 = 10;

/// Connection settings.
#[derive(Clone, Debug)]
pub struct RtdeConfig {
    /// Controller host name or address.
    pub host: String,
    /// RTDE port (30004).
    pub rtde_port: u16,
    /// Script port the program is uploaded on (30002 primary or 30003 secondary).
    pub script_port: u16,
    /// Output frequency, Hz (125 on a CB3).
    pub frequency: f64,
    /// How long a read may block before the connection counts as lost.
    pub read_timeout: Duration,
    /// Connect timeout for each socket.
    pub connect_timeout: Duration,
    /// Time the program has to report ready after the upload.
    pub handshake_timeout: Duration,
    /// Upload the servo program and wait for its handshake (false: only RTDE).
    pub upload_script: bool,
    /// Servo program parameters (register range included).
    pub script: ScriptParams,
}

impl Default for RtdeConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            rtde_port: 30004,
            script_port: 30002,
            frequency: 125.0,
            read_timeout: Duration::from_millis(100),
            connect_timeout: Duration::from_secs(2),
            handshake_timeout: Duration::from_secs(5),
            upload_script: true,
            script: ScriptParams::default(),
        }
    }
}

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

/// A connected, started RTDE session with the servo program running.
#[derive(Debug)]
pub struct RtdeClient {
    stream: TcpStream,
    framer: Framer,
    codec: ClientCodec,
    out: [u8; 512],
    version: ControllerVersion,
    last_text_level: Option<u8>,
    watchdog: i32,
    read_timeout: Duration,
    last_state: Instant,
}

fn resolve(host: &str, port: u16) -> Result<SocketAddr, RtdeError> {
    (host, port)
        .to_socket_addrs()?
        .next()
        .ok_or(RtdeError::Io(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "no address for host",
        )))
}

impl RtdeClient {
    /// Blocking set-up; see the module documentation.
    pub fn connect(cfg: &RtdeConfig) -> Result<Self, RtdeError> {
        let addr = resolve(&cfg.host, cfg.rtde_port)?;
        let stream = TcpStream::connect_timeout(&addr, cfg.connect_timeout)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(cfg.read_timeout.max(Duration::from_millis(1))))?;
        let mut c = Self {
            stream,
            framer: Framer::new(),
            codec: ClientCodec::new(0, 0),
            out: [0; 512],
            version: ControllerVersion::default(),
            last_text_level: None,
            watchdog: 0,
            read_timeout: cfg.read_timeout.max(Duration::from_millis(1)),
            last_state: Instant::now(),
        };
        let mut buf = vec![0u8; MAX_PACKAGE_LEN];

        let n = encode::request_protocol_version(&mut buf, PROTOCOL_VERSION)?;
        match c.request(&buf[..n], PackageType::RequestProtocolVersion)? {
            Reply::ProtocolVersion(true) => {}
            _ => return Err(RtdeError::Refused("protocol version 2")),
        }
        let n = encode::get_controller_version(&mut buf)?;
        c.version = match c.request(&buf[..n], PackageType::GetControllerVersion)? {
            Reply::ControllerVersion(v) => v,
            _ => return Err(RtdeError::Unexpected("controller version reply")),
        };

        let range = cfg.script.registers;
        let names = output_names(range);
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let n = encode::setup_outputs(&mut buf, cfg.frequency, &refs)?;
        let out_id = match c.request(&buf[..n], PackageType::SetupOutputs)? {
            Reply::SetupOutputs { recipe_id, types } => {
                let r = Recipe::from_reply(recipe_id, types)?;
                if recipe_id == 0 || r.types() != OUTPUT_TYPES {
                    return Err(RtdeError::Refused("output recipe"));
                }
                recipe_id
            }
            _ => return Err(RtdeError::Unexpected("output set-up reply")),
        };
        let names = input_names(range);
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let n = encode::setup_inputs(&mut buf, &refs)?;
        let in_id = match c.request(&buf[..n], PackageType::SetupInputs)? {
            Reply::SetupInputs { recipe_id, types } => {
                let r = Recipe::from_reply(recipe_id, types)?;
                if recipe_id == 0 || r.types() != INPUT_TYPES {
                    return Err(RtdeError::Refused("input recipe"));
                }
                recipe_id
            }
            _ => return Err(RtdeError::Unexpected("input set-up reply")),
        };
        c.codec = ClientCodec::new(out_id, in_id);

        // Hold still with a fresh counter before anything runs.
        c.send(&ServoCommand {
            gripper: -1.0,
            watchdog: 1,
            ..Default::default()
        })?;
        let n = encode::start(&mut buf)?;
        match c.request(&buf[..n], PackageType::Start)? {
            Reply::Start(true) => {}
            _ => return Err(RtdeError::Refused("start")),
        }
        let mut s = RobotStateSample::default();
        c.receive(&mut s)?;
        if cfg.upload_script {
            c.upload_and_handshake(cfg, &mut s)?;
        }
        Ok(c)
    }

    fn upload_and_handshake(
        &mut self,
        cfg: &RtdeConfig,
        s: &mut RobotStateSample,
    ) -> Result<(), RtdeError> {
        let addr = resolve(&cfg.host, cfg.script_port)?;
        let mut script = TcpStream::connect_timeout(&addr, cfg.connect_timeout)?;
        script.write_all(cfg.script.render().as_bytes())?;
        script.flush()?;
        let _ = script.shutdown(std::net::Shutdown::Write);
        let start = Instant::now();
        loop {
            self.receive(s)?;
            let hold = ServoCommand {
                target_tcp_pose: s.actual_tcp_pose,
                gripper: -1.0,
                active: false,
                watchdog: self.watchdog,
            };
            self.send(&hold)?;
            // The echo proves the running program reads this session's counter.
            let echo_fresh = (self.watchdog.wrapping_sub(s.watchdog_echo) as u32) <= 8;
            if s.program_running() && s.script_state == ScriptState::Ready && echo_fresh {
                return Ok(());
            }
            if start.elapsed() > cfg.handshake_timeout {
                return Err(RtdeError::Script(
                    "no handshake from the servo program before the timeout",
                ));
            }
        }
    }

    /// Sends a request and waits for the reply of type `ty` (text messages in between are
    /// noted and skipped).
    fn request(&mut self, pkg: &[u8], ty: PackageType) -> Result<Reply<'_>, RtdeError> {
        self.stream.write_all(pkg)?;
        // A controller that keeps talking (state packages, text) but never answers must not
        // hold the set-up forever: the reply is due within `SETUP_REPLY_PERIODS` read
        // timeouts, however much else arrives meanwhile.
        let deadline = Instant::now() + self.read_timeout * SETUP_REPLY_PERIODS;
        loop {
            if Instant::now() > deadline {
                return Err(RtdeError::Timeout);
            }
            // Find the reply in what is buffered (the borrow checker wants the scan split from
            // the return).
            let mut found = false;
            while let Some(p) = self.framer.next_package()? {
                if p.ty == ty {
                    found = true;
                    break;
                }
                match p.ty {
                    PackageType::TextMessage => {
                        if let Reply::Text { level, .. } = Reply::decode(p.ty, p.payload)? {
                            self.last_text_level = Some(level);
                        }
                    }
                    PackageType::DataPackage => {}
                    _ => return Err(RtdeError::Unexpected("a reply of another type")),
                }
            }
            if found {
                break;
            }
            self.fill()?;
        }
        // The package just taken is still in the buffer right before `start`; decode it again
        // from the framer's last slice.
        let p = self
            .framer
            .last_package()
            .ok_or(RtdeError::Unexpected("reply vanished"))?;
        Reply::decode(p.ty, p.payload)
    }

    /// One blocking read into the framer; returns the byte count.
    fn fill(&mut self) -> Result<usize, RtdeError> {
        let space = self.framer.space();
        match self.stream.read(space) {
            Ok(0) => Err(RtdeError::Closed),
            Ok(n) => {
                self.framer.commit(n);
                Ok(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Err(RtdeError::Timeout)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Decodes every package already buffered; returns whether a state package was among
    /// them (the newest one is left in `out`).
    fn drain_buffered(&mut self, out: &mut RobotStateSample) -> Result<bool, RtdeError> {
        let mut got = false;
        while let Some(p) = self.framer.next_package()? {
            match p.ty {
                PackageType::DataPackage => {
                    self.codec.decode_data_package(p.payload, out)?;
                    got = true;
                }
                PackageType::TextMessage => {
                    if let Reply::Text { level, .. } = Reply::decode(p.ty, p.payload)? {
                        self.last_text_level = Some(level);
                    }
                }
                _ => return Err(RtdeError::Unexpected("a control reply while streaming")),
            }
        }
        Ok(got)
    }

    /// One read that does not wait (`MSG_DONTWAIT`, the socket itself stays blocking for
    /// the set-up and [`Self::receive`]); returns the byte count, 0 when nothing is waiting.
    fn fill_now(&mut self) -> Result<usize, RtdeError> {
        let fd = self.stream.as_raw_fd();
        let space = self.framer.space();
        if space.is_empty() {
            return Ok(0);
        }
        // SAFETY: `space` is a valid, exclusively borrowed buffer of `space.len()` bytes for
        // the duration of the call, and `fd` is the open socket owned by `self.stream`.
        let n = unsafe {
            libc::recv(
                fd,
                space.as_mut_ptr().cast::<libc::c_void>(),
                space.len(),
                libc::MSG_DONTWAIT,
            )
        };
        if n > 0 {
            self.framer.commit(n as usize);
            return Ok(n as usize);
        }
        if n == 0 {
            return Err(RtdeError::Closed);
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            std::io::ErrorKind::WouldBlock => Ok(0),
            std::io::ErrorKind::Interrupted => Ok(0),
            _ => Err(e.into()),
        }
    }

    /// Takes what the controller sent without waiting: decodes the newest state package
    /// received since the last call into `out` and returns `true`, or returns `false` (with
    /// `out` untouched) when none arrived. Does not allocate. Errors mean the connection is
    /// lost, as for [`Self::receive`]: the peer closed it ([`RtdeError::Closed`]), sent
    /// something malformed, or sent no state package for longer than the configured
    /// `read_timeout` ([`RtdeError::Timeout`]).
    pub fn try_receive(&mut self, out: &mut RobotStateSample) -> Result<bool, RtdeError> {
        // Decode into a scratch copy so a `false` return leaves `out` as it was.
        let mut newest = *out;
        let mut got = self.drain_buffered(&mut newest)?;
        while self.fill_now()? > 0 {
            got |= self.drain_buffered(&mut newest)?;
        }
        if got {
            *out = newest;
            self.last_state = Instant::now();
            Ok(true)
        } else if self.last_state.elapsed() > self.read_timeout {
            Err(RtdeError::Timeout)
        } else {
            Ok(false)
        }
    }

    /// Blocks until at least one state package arrived and decodes the newest of those
    /// received into `out`. Does not allocate. An error means the connection is lost.
    pub fn receive(&mut self, out: &mut RobotStateSample) -> Result<(), RtdeError> {
        let mut got = false;
        let mut more = false;
        loop {
            got |= self.drain_buffered(out)?;
            // A read that did not fill the buffer drained the socket: nothing newer waits.
            if got && !more {
                self.last_state = Instant::now();
                return Ok(());
            }
            let room = self.framer.space().len();
            more = self.fill()? == room;
        }
    }

    /// Writes one command (the watchdog counter is the caller's). Does not allocate.
    pub fn send(&mut self, cmd: &ServoCommand) -> Result<(), RtdeError> {
        let n = self.codec.encode_command(cmd, &mut self.out)?;
        self.stream.write_all(&self.out[..n])?;
        self.watchdog = cmd.watchdog.wrapping_add(1);
        Ok(())
    }

    /// Asks the program to stop the arm and end.
    pub fn stop_program(&mut self) -> Result<(), RtdeError> {
        let n = self.codec.encode_stop(self.watchdog, &mut self.out)?;
        self.stream.write_all(&self.out[..n])?;
        Ok(())
    }

    /// The watchdog counter value the next command should carry (one past the last sent), so
    /// the caller's counter continues from the set-up's.
    pub fn next_watchdog(&self) -> i32 {
        self.watchdog
    }

    /// The controller version read at set-up.
    pub fn controller_version(&self) -> ControllerVersion {
        self.version
    }

    /// The codec (recipe ids) of this session.
    pub fn codec(&self) -> &ClientCodec {
        &self.codec
    }

    /// Level of the last text message the controller sent, if any (0 exception … 3 info).
    pub fn last_text_level(&self) -> Option<u8> {
        self.last_text_level
    }
}
