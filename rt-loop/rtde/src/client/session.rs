//! The socket half of the client: the blocking set-up ([`RtdeClient::connect`]) and the
//! non-allocating per-cycle reads and writes over the RTDE connection.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use super::codec::{
    ClientCodec, INPUT_TYPES, OUTPUT_TYPES, RobotStateSample, ServoCommand, input_names,
    output_names,
};
use super::rx_stamp::{clock_ns, enable_rx_timestamps, rx_stamp_of};
use crate::RtdeError;
use crate::messages::{ControllerVersion, PROTOCOL_VERSION, Reply, encode};
use crate::recipe::Recipe;
use crate::script::{ScriptParams, ScriptState};
use crate::wire::{Framer, MAX_PACKAGE_LEN, PackageType};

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

/// What a non-blocking read left in the socket.
enum Fill {
    /// The read filled the buffer's room: more bytes may be waiting.
    Full,
    /// The read took less than the room, or nothing: the socket is drained.
    Drained,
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
    /// The kernel's receive time of the newest bytes read without waiting, on
    /// CLOCK_MONOTONIC (from `SO_TIMESTAMPNS`); `None` until one arrived or where the socket
    /// gives none.
    rx_stamp_ns: Option<u64>,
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
            rx_stamp_ns: None,
        };
        enable_rx_timestamps(c.stream.as_raw_fd());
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
    /// the set-up and [`Self::receive`]); says whether it filled the buffer's room (more may
    /// wait) or not (the socket is drained). The kernel's receive stamp of the bytes read, if
    /// it gave one, goes to `rx_stamp_ns`.
    fn fill_now(&mut self) -> Result<Fill, RtdeError> {
        let fd = self.stream.as_raw_fd();
        let space = self.framer.space();
        if space.is_empty() {
            return Ok(Fill::Drained);
        }
        let room = space.len();
        let mut iov = libc::iovec {
            iov_base: space.as_mut_ptr().cast::<libc::c_void>(),
            iov_len: space.len(),
        };
        // Room for one SCM_TIMESTAMPNS control message (a cmsghdr and a timespec), aligned.
        let mut control = [0u64; 8];
        // SAFETY: an all-zero msghdr is a valid "no name, no buffers" header; the fields
        // used are set below.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast::<libc::c_void>();
        msg.msg_controllen = std::mem::size_of_val(&control) as _;
        // SAFETY: `msg` points at `iov` (the framer's free space, exclusively borrowed, of
        // `iov_len` bytes) and at `control` (64 writable bytes), all alive for the call; `fd`
        // is the open socket owned by `self.stream`.
        let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
        if n > 0 {
            self.framer.commit(n as usize);
            if let Some(real) = rx_stamp_of(&msg) {
                // The stamp is CLOCK_REALTIME: carry it over to CLOCK_MONOTONIC by how long
                // ago it was.
                let ago = clock_ns(libc::CLOCK_REALTIME).saturating_sub(real);
                self.rx_stamp_ns = Some(clock_ns(libc::CLOCK_MONOTONIC).saturating_sub(ago));
            }
            return Ok(if n as usize == room {
                Fill::Full
            } else {
                Fill::Drained
            });
        }
        if n == 0 {
            return Err(RtdeError::Closed);
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            std::io::ErrorKind::WouldBlock => Ok(Fill::Drained),
            std::io::ErrorKind::Interrupted => Ok(Fill::Drained),
            _ => Err(e.into()),
        }
    }

    /// Waits until the controller's next bytes can be read or `timeout_ns` passed (`ppoll`,
    /// restarted when a signal interrupts it); returns whether bytes are waiting. A package
    /// already complete in the buffer counts as waiting. Does not allocate. This is what a
    /// loop paced by the robot sleeps in: it wakes when the state package arrives.
    pub fn wait_readable(&mut self, timeout_ns: u64) -> Result<bool, RtdeError> {
        if self.framer.has_package() {
            return Ok(true);
        }
        let give_up = clock_ns(libc::CLOCK_MONOTONIC).saturating_add(timeout_ns);
        let mut fds = libc::pollfd {
            fd: self.stream.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        loop {
            let left = give_up.saturating_sub(clock_ns(libc::CLOCK_MONOTONIC));
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            // SAFETY: `fds` is one valid pollfd for the open socket, `ts` a valid timespec,
            // and a null signal mask keeps the thread's own.
            let rc = unsafe { libc::ppoll(&mut fds, 1, &ts, std::ptr::null()) };
            if rc > 0 {
                if fds.revents & (libc::POLLERR | libc::POLLNVAL) != 0 {
                    return Err(RtdeError::Closed);
                }
                // POLLIN or POLLHUP: the read that follows says which.
                return Ok(true);
            }
            if rc == 0 {
                return Ok(false);
            }
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e.into());
            }
        }
    }

    /// When the kernel received the newest bytes taken by [`Self::try_receive`], on
    /// CLOCK_MONOTONIC; `None` before the first such read or where the OS gives no stamps.
    /// A loop paced by the robot measures its wake-up latency from it.
    pub fn last_receive_ns(&self) -> Option<u64> {
        self.rx_stamp_ns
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
        // A read that did not fill the room drained the socket: nothing newer waits, and
        // asking again would only cost a system call that finds nothing.
        loop {
            let fill = self.fill_now()?;
            got |= self.drain_buffered(&mut newest)?;
            if let Fill::Drained = fill {
                break;
            }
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
