//! The socket edge of the simulator: RTDE (30004), the script ports (30002 primary, 30003
//! secondary) and the dashboard (29999), all on one address (loopback by default), around one
//! [`UrSim`] stepped by a 125 Hz real-time tick thread.

use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rtde::{Framer, RtdeError};
use shm_types::clock::monotonic_now_ns;

use super::command_timing::{CommandTiming, CommandTimingStats};
use super::dashboard;
use super::rtde_session::{InputOwners, RtdeSession};
use super::sim::{CYCLE_NS, SimConfig, UrSim};
use super::trace::TraceWriter;
use tick::{close_timing, tick};

mod tick;

/// Where the servers listen.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Address to bind (loopback unless told otherwise).
    pub bind: IpAddr,
    /// RTDE port (30004; 0 picks a free one).
    pub rtde_port: u16,
    /// Primary script port (30002; 0 picks a free one).
    pub primary_port: u16,
    /// Secondary script port (30003; 0 picks a free one).
    pub secondary_port: u16,
    /// Dashboard port (29999; 0 picks a free one).
    pub dashboard_port: u16,
    /// The controller.
    pub sim: SimConfig,
    /// Write a [`crate::trace`] of every controller cycle to this file (a new one).
    pub trace: Option<std::path::PathBuf>,
    /// SCHED_FIFO priority of the controller's tick thread (0: normal scheduling), as a
    /// real controller's cycle runs; in-process users (benchmarks) set it.
    pub tick_priority: i32,
    /// CPU the tick thread is pinned to (negative: any).
    pub tick_cpu: i32,
    /// How fast the controller's clock runs against this host's, parts per million: a real
    /// controller's crystal is some tens of ppm off, so a client on its own timer drifts
    /// against the controller's cycle. 0: the host's clock exactly.
    pub clock_ppm: f64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self::with_port_offset(IpAddr::V4(Ipv4Addr::LOCALHOST), 0)
    }
}

impl ServerConfig {
    /// The standard ports plus `offset` on `bind`.
    pub fn with_port_offset(bind: IpAddr, offset: u16) -> Self {
        Self {
            bind,
            rtde_port: 30004 + offset,
            primary_port: 30002 + offset,
            secondary_port: 30003 + offset,
            dashboard_port: 29999 + offset,
            sim: SimConfig::default(),
            trace: None,
            tick_priority: 0,
            tick_cpu: -1,
            clock_ppm: 0.0,
        }
    }

    /// Free ports chosen by the system on loopback (for tests of this project's own client).
    pub fn ephemeral() -> Self {
        Self {
            rtde_port: 0,
            primary_port: 0,
            secondary_port: 0,
            dashboard_port: 0,
            ..Self::default()
        }
    }
}

/// Addresses the servers got.
#[derive(Clone, Copy, Debug)]
pub struct BoundAddrs {
    /// RTDE.
    pub rtde: SocketAddr,
    /// Primary script port.
    pub primary: SocketAddr,
    /// Secondary script port.
    pub secondary: SocketAddr,
    /// Dashboard.
    pub dashboard: SocketAddr,
}

struct Conn {
    session: RtdeSession,
    stream: TcpStream,
    timing: CommandTiming,
}

pub(crate) struct Core {
    pub(crate) sim: UrSim,
    owners: InputOwners,
    conns: Vec<(u64, Conn)>,
    /// Command timing of the connections closed so far.
    timing_closed: CommandTimingStats,
}

pub(crate) struct Shared {
    core: Mutex<Core>,
    stop: AtomicBool,
    next_id: AtomicU64,
}

impl Shared {
    pub(crate) fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, Core> {
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The running simulator. Dropping it stops every thread and closes every socket.
pub struct UrSimServer {
    shared: Arc<Shared>,
    addrs: BoundAddrs,
    threads: Vec<JoinHandle<()>>,
}

impl UrSimServer {
    /// Binds every port and starts the threads.
    pub fn start(cfg: ServerConfig) -> std::io::Result<Self> {
        let bind = |p: u16| -> std::io::Result<TcpListener> {
            let l = TcpListener::bind(SocketAddr::new(cfg.bind, p))?;
            l.set_nonblocking(true)?;
            Ok(l)
        };
        let (rtde, primary, secondary, dash) = (
            bind(cfg.rtde_port)?,
            bind(cfg.primary_port)?,
            bind(cfg.secondary_port)?,
            bind(cfg.dashboard_port)?,
        );
        let addrs = BoundAddrs {
            rtde: rtde.local_addr()?,
            primary: primary.local_addr()?,
            secondary: secondary.local_addr()?,
            dashboard: dash.local_addr()?,
        };
        let shared = Arc::new(Shared {
            core: Mutex::new(Core {
                sim: UrSim::new(cfg.sim.clone(), monotonic_now_ns()),
                owners: InputOwners::new(),
                conns: Vec::new(),
                timing_closed: CommandTimingStats::default(),
            }),
            stop: AtomicBool::new(false),
            next_id: AtomicU64::new(1),
        });
        let trace = cfg
            .trace
            .as_deref()
            .map(|p| {
                TraceWriter::create(p).map_err(|e| {
                    std::io::Error::new(e.kind(), format!("trace {}: {e}", p.display()))
                })
            })
            .transpose()?;
        let mut threads = Vec::new();
        let s = shared.clone();
        // A controller whose clock runs fast has shorter cycles on the host's clock.
        let cfg_period_ns = CYCLE_NS as f64 / (1.0 + cfg.clock_ppm.clamp(-1e4, 1e4) * 1e-6);
        let tick_rt = rt_loop::rt_setup::RtConfig {
            priority: cfg.tick_priority,
            cpu: cfg.tick_cpu,
            lock_memory: false,
            prefault_stack_kib: 0,
            ..Default::default()
        };
        threads.push(
            std::thread::Builder::new()
                .name("ur-sim-tick".into())
                .spawn(move || {
                    if tick_rt.priority > 0 || tick_rt.cpu >= 0 {
                        let report = rt_loop::rt_setup::apply(&tick_rt);
                        if report.degraded() {
                            for line in report.lines() {
                                eprintln!("ur-sim: tick thread: {line}");
                            }
                        }
                    }
                    tick(s, trace, cfg_period_ns)
                })?,
        );
        for (l, kind) in [
            (rtde, Kind::Rtde),
            (primary, Kind::Script),
            (secondary, Kind::Script),
            (dash, Kind::Dashboard),
        ] {
            let s = shared.clone();
            threads.push(
                std::thread::Builder::new()
                    .name("ur-sim-accept".into())
                    .spawn(move || accept(l, kind, s))?,
            );
        }
        Ok(Self {
            shared,
            addrs,
            threads,
        })
    }

    /// Bound addresses.
    pub fn addrs(&self) -> BoundAddrs {
        self.addrs
    }

    /// The command timing of every RTDE connection so far, closed and open ones together
    /// ([`crate::command_timing`]).
    pub fn command_timing(&self) -> CommandTimingStats {
        let core = self.shared.lock();
        let mut all = core.timing_closed.clone();
        for (_, c) in &core.conns {
            all.merge(c.timing.stats());
        }
        all
    }

    /// Starts every connection's command timing afresh (and forgets the closed ones'), so
    /// that [`Self::command_timing`] covers only what follows (a benchmark's run, not its
    /// set-up).
    pub fn reset_command_timing(&self) {
        let mut core = self.shared.lock();
        core.timing_closed = CommandTimingStats::default();
        for (_, c) in core.conns.iter_mut() {
            c.timing.reset_stats();
        }
    }

    /// Runs `f` on the simulator under its lock (tests and tools inspect or perturb it).
    pub fn with_sim<R>(&self, f: impl FnOnce(&mut UrSim) -> R) -> R {
        f(&mut self.shared.lock().sim)
    }

    /// Blocks until the servers stop (never, unless the process is told to quit).
    pub fn wait(mut self) {
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for UrSimServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        let mut core = self.shared.lock();
        for (_, c) in core.conns.drain(..) {
            let _ = c.stream.shutdown(Shutdown::Both);
        }
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Rtde,
    Script,
    Dashboard,
}

impl Kind {
    /// The name of the thread that serves one client of this interface (under 16 bytes,
    /// so Linux's comm shows it whole).
    fn worker_name(self) -> &'static str {
        match self {
            Kind::Rtde => "ur-sim-rtde",
            Kind::Script => "ur-sim-script",
            Kind::Dashboard => "ur-sim-dash",
        }
    }
}

fn accept(l: TcpListener, kind: Kind, s: Arc<Shared>) {
    let mut workers: Vec<JoinHandle<()>> = Vec::new();
    while !s.stop.load(Ordering::Acquire) {
        match l.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
                let s2 = s.clone();
                let h = std::thread::Builder::new()
                    .name(kind.worker_name().into())
                    .spawn(move || match kind {
                        Kind::Rtde => serve_rtde(stream, s2),
                        Kind::Script => serve_script(stream, s2),
                        Kind::Dashboard => dashboard::serve(stream, &s2),
                    })
                    .expect("spawn ur-sim client thread");
                workers.push(h);
                workers.retain(|h| !h.is_finished());
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for h in workers {
        let _ = h.join();
    }
}

fn serve_rtde(mut stream: TcpStream, s: Arc<Shared>) {
    let id = s.next_id.fetch_add(1, Ordering::Relaxed);
    let Ok(write_half) = stream.try_clone() else {
        return;
    };
    let _ = write_half.set_write_timeout(Some(Duration::from_millis(200)));
    s.lock().conns.push((
        id,
        Conn {
            session: RtdeSession::new(id),
            stream: write_half,
            timing: CommandTiming::new(),
        },
    ));
    let mut framer = Framer::new();
    let mut reply = Vec::with_capacity(4096);
    let result: Result<(), RtdeError> = (|| {
        while !s.stop.load(Ordering::Acquire) {
            let n = match stream.read(framer.space()) {
                Ok(0) => return framer.finish(),
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            framer.commit(n);
            while let Some(pkg) = framer.next_package()? {
                let mut guard = s.lock();
                let core = &mut *guard;
                let Some(pos) = core.conns.iter().position(|(k, _)| *k == id) else {
                    return Err(RtdeError::Closed);
                };
                reply.clear();
                let conn = &mut core.conns[pos].1;
                if pkg.ty == rtde::PackageType::DataPackage {
                    conn.timing.on_command(monotonic_now_ns());
                }
                conn.session
                    .handle(pkg, &mut core.sim, &mut core.owners, &mut reply)?;
                if !reply.is_empty() {
                    conn.stream.write_all(&reply)?;
                }
            }
        }
        Ok(())
    })();
    let mut core = s.lock();
    if let Some(i) = core.conns.iter().position(|(k, _)| *k == id) {
        let (_, c) = core.conns.remove(i);
        c.session.release(&mut core.owners);
        let core = &mut *core;
        close_timing(&mut core.timing_closed, &c.timing);
    }
    if let Err(e) = result {
        let text = format!("RTDE connection closed: {e}");
        drop(core);
        eprintln!("ur-sim: {text}");
    }
    let _ = stream.shutdown(Shutdown::Both);
}

/// Largest script the script ports take.
const MAX_SCRIPT_LEN: usize = 1 << 20;

fn serve_script(mut stream: TcpStream, s: Arc<Shared>) {
    // A script is complete when its top-level `def` is closed by an unindented `end`, or when
    // the client stops sending (shutdown, or a pause of 100 ms after some bytes).
    let mut text = Vec::new();
    let mut buf = [0u8; 8192];
    while !s.stop.load(Ordering::Acquire) {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                text.extend_from_slice(&buf[..n]);
                if text.len() > MAX_SCRIPT_LEN {
                    return;
                }
                if complete(&text) {
                    load(&s, &text);
                    text.clear();
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if !text.is_empty() {
                    load(&s, &text);
                    text.clear();
                }
            }
            Err(_) => return,
        }
    }
    if !text.is_empty() {
        load(&s, &text);
    }
}

fn complete(text: &[u8]) -> bool {
    let t = String::from_utf8_lossy(text);
    t.lines().any(|l| l.starts_with("def "))
        && t.lines().rev().find(|l| !l.trim().is_empty()) == Some("end")
}

fn load(s: &Shared, text: &[u8]) {
    let t = String::from_utf8_lossy(text);
    let _ = s.lock().sim.load_script(&t);
}
