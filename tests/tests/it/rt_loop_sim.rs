//! The rt-loop's process loop (RTDE link, iceoryx2 chunk port, UDP nudge input, core) driving
//! the simulated UR10 over loopback sockets, with a scripted chunk source: the arm follows the
//! chunk path with bounded tracking error; when the source dies the arm holds and stops without
//! a jump and stays stopped; a held nudge shifts the executed path by the filtered offset. A
//! counting allocator proves the loop body over the real RTDE link (non-blocking receive,
//! state-package decode, input-package encode and send) allocates nothing. Paced by the
//! robot, the loop answers every controller cycle with one command (the simulator counts),
//! where a timer-paced loop against a controller clock that runs off leaves cycles empty.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use bench::jitter::serve_chunks;
use nalgebra::Vector3;
use rt_loop::control_core::{Command, CoreConfig, CycleOutput, LoopState, StopReason};
use rt_loop::control_loop::ControlLoop;
use rt_loop::nudge_input::NudgeInput;
use rt_loop::nudge_packet::{NudgePacket, PACKET_LEN};
use rt_loop::ports::LoopPorts;
use rt_loop::robot_link::RobotLink;
use rt_loop::rt_setup::{Pacing, sleep_until};
use rt_loop::rtde_link::RtdeLink;
use rtde::{RtdeClient, RtdeConfig, ScriptParams};
use shm_types::clock::monotonic_now_ns;
use shm_types::dims::CONTROL_PERIOD_NS;
use shm_types::{Action, Pose};
use ur_sim::{ServerConfig, UrSimServer};

struct Counting;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn note() {
    let _ = COUNTING.try_with(|c| {
        if c.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; only counts (on this thread) on the side.
unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        note();
        // SAFETY: same layout contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: std::alloc::Layout) -> *mut u8 {
        note();
        // SAFETY: same layout contract as the caller's.
        unsafe { std::alloc::System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, size: usize) -> *mut u8 {
        note();
        // SAFETY: `ptr` came from `System` with `layout`; same contract as the caller's.
        unsafe { std::alloc::System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Path speed: a 4 cm radius circle at 0.5 rad/s (2 cm/s), starting where the arm is.
fn path_at(start: Pose, t0_ns: u64, t_ns: u64) -> Action {
    let t = t_ns.saturating_sub(t0_ns) as f64 * 1e-9;
    let w = 0.5;
    let d = Vector3::new(0.04 * (w * t).sin(), 0.04 * (1.0 - (w * t).cos()), 0.0);
    Action::new(Pose::new(start.position + d, start.rotation), 1.0)
}

struct Rig {
    server: UrSimServer,
    lp: ControlLoop<'static, RtdeLink>,
    nudge_addr: std::net::SocketAddr,
    answer: Arc<AtomicBool>,
    stop_source: Arc<AtomicBool>,
    source: Option<JoinHandle<anyhow::Result<u64>>>,
    start: Pose,
    t0_ns: u64,
    // Last, so the lock is released after everything else is dropped.
    _serial: std::sync::MutexGuard<'static, ()>,
}

impl Rig {
    fn new(name: &str) -> Self {
        Self::with_server(name, ServerConfig::ephemeral())
    }

    fn with_server(name: &str, server_config: ServerConfig) -> Self {
        let serial = integration_tests::one_at_a_time();
        let server = UrSimServer::start(server_config).expect("simulator starts");
        let a = server.addrs();
        // Ports and the nudge socket first, as rt-loop does: the servo program's watchdog runs
        // from the handshake on, and iceoryx2's set-up can be slow on a loaded machine.
        let prefix = format!("rt-loop-sim-{name}-{}", std::process::id());
        let ports = LoopPorts::open(&prefix).expect("iceoryx2 ports");
        let nudge = NudgeInput::bind("127.0.0.1:0".parse().unwrap()).expect("nudge socket");
        let nudge_addr = nudge.local_addr().unwrap();
        let client = RtdeClient::connect(&RtdeConfig {
            host: a.rtde.ip().to_string(),
            rtde_port: a.rtde.port(),
            script_port: a.primary.port(),
            read_timeout: Duration::from_millis(500),
            // A shared test machine may stall a thread for tens of ms; the watchdogs are
            // widened so the scenarios test the loop, not the scheduler.
            script: ScriptParams {
                watchdog_cycles: 60,
                ..Default::default()
            },
            ..Default::default()
        })
        .expect("RTDE set-up and servo program handshake");
        let link = RtdeLink::new(client).expect("first state package");
        let mut config = CoreConfig::default();
        // The state watchdog is tested on its own (control_core); here a stalled test thread
        // must not stop the scenarios.
        config.watchdog.state_timeout_s = 2.0;
        let lp = ControlLoop::new(
            config,
            link,
            Some(ports),
            Some(nudge),
            None,
            1,
            2_000_000_000,
        )
        .expect("first robot state");
        let start = Pose::from_rtde(&lp.link().sample().actual_tcp_pose);
        let t0_ns = monotonic_now_ns() + 300_000_000;
        let answer = Arc::new(AtomicBool::new(true));
        let stop_source = Arc::new(AtomicBool::new(false));
        let source = {
            let (a, s) = (answer.clone(), stop_source.clone());
            std::thread::Builder::new()
                .name("chunk-source".into())
                .spawn(move || {
                    serve_chunks(&prefix, Duration::from_millis(40), &s, &a, |t| {
                        path_at(start, t0_ns, t)
                    })
                })
                .expect("spawn chunk-source thread")
        };
        Self {
            server,
            lp,
            nudge_addr,
            answer,
            stop_source,
            source: Some(source),
            start,
            t0_ns,
            _serial: serial,
        }
    }

    fn path(&self, t_ns: u64) -> Action {
        path_at(self.start, self.t0_ns, t_ns)
    }

    /// Runs `cycles` cycles at 125 Hz; `f(now, out, actual TCP position)` after each.
    fn drive(&mut self, cycles: usize, mut f: impl FnMut(u64, &CycleOutput, Vector3<f64>)) {
        self.drive_timed(cycles, |now, out, actual, _| f(now, out, actual));
    }

    /// [`Self::drive`], also passing the controller's timestamp of the state (s).
    fn drive_timed(
        &mut self,
        cycles: usize,
        mut f: impl FnMut(u64, &CycleOutput, Vector3<f64>, f64),
    ) {
        let mut deadline = monotonic_now_ns() + CONTROL_PERIOD_NS;
        for _ in 0..cycles {
            sleep_until(deadline);
            let now = monotonic_now_ns();
            let out = self.lp.cycle(now);
            let sample = self.lp.link().sample();
            let p = sample.actual_tcp_pose;
            f(now, &out, Vector3::new(p[0], p[1], p[2]), sample.timestamp);
            deadline = (deadline + CONTROL_PERIOD_NS).max(monotonic_now_ns());
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop_source.store(true, Ordering::Relaxed);
        if let Some(s) = self.source.take() {
            let _ = s.join();
        }
    }
}

fn servo_position(out: &CycleOutput) -> Option<Vector3<f64>> {
    match out.command {
        Command::Servo { pose, .. } => Some(pose.position),
        _ => None,
    }
}

#[test]
fn chunk_stream_moves_the_arm_then_a_dead_source_holds_and_stops_it() {
    let mut rig = Rig::new("track");
    // 3 s of tracking.
    let (mut servoed, mut worst_track, mut worst_cmd) = (0, 0.0f64, 0.0f64);
    let mut x_range = (f64::MAX, f64::MIN);
    let mut last_state = LoopState::WaitingForChunk;
    let mut path_pts = Vec::new();
    rig.drive(375, |now, out, actual| {
        last_state = out.state;
        if let Some(cmd) = servo_position(out) {
            servoed += 1;
            // Holding (a chunk late on a loaded machine) leaves the path by design.
            if out.state == LoopState::Running {
                path_pts.push((now, cmd, actual));
            }
        }
        x_range = (x_range.0.min(actual.x), x_range.1.max(actual.x));
    });
    assert_eq!(
        last_state,
        LoopState::Running,
        "the loop runs the chunk stream"
    );
    assert!(servoed > 250, "servoed only {servoed} cycles");
    // Skip the start (first chunk, blend from the start pose); then compare.
    for (now, cmd, actual) in path_pts.iter().skip(60) {
        let on_path = rig.path(*now).pose.position;
        worst_cmd = worst_cmd.max((cmd - on_path).norm());
        worst_track = worst_track.max((actual - cmd).norm());
    }
    assert!(
        x_range.1 - x_range.0 > 0.02,
        "the arm moved {:.4} m along x",
        x_range.1 - x_range.0
    );
    assert!(
        worst_cmd < 0.005,
        "command off the chunk path by {worst_cmd:.4} m"
    );
    assert!(worst_track < 0.01, "tracking error {worst_track:.4} m");

    // The chunk source dies: hold, then stop, without a jump.
    rig.answer.store(false, Ordering::Relaxed);
    let mut prev: Option<(Vector3<f64>, f64)> = None;
    let (mut max_step, mut stopped_at, mut reason) = (0.0f64, None, None);
    let mut k = 0;
    let mut after_stop = Vec::new();
    rig.drive_timed(500, |_, out, actual, stamp| {
        // Per controller cycle: a stalled test thread sees several cycles' motion at once.
        if let Some((p, t)) = prev {
            let cycles = ((stamp - t) / 0.008).round().max(1.0);
            max_step = max_step.max((actual - p).norm() / cycles);
        }
        prev = Some((actual, stamp));
        if out.state == LoopState::Stopped && stopped_at.is_none() {
            stopped_at = Some(k);
            reason = out.stop_reason;
        }
        if stopped_at.is_some() {
            after_stop.push(actual);
        }
        k += 1;
    });
    let stopped_at = stopped_at.expect("the loop stops once the chunks run out");
    assert_eq!(reason, Some(StopReason::Starved));
    assert!(stopped_at < 400, "stopped after {stopped_at} cycles");
    // 2 cm/s is 0.16 mm a controller cycle; a jump would be far more.
    assert!(max_step < 0.001, "largest TCP step {max_step:.5} m a cycle");
    let settled = after_stop.len().saturating_sub(30);
    let drift = (after_stop[after_stop.len() - 1] - after_stop[settled]).norm();
    assert!(
        drift < 0.0005,
        "the arm still moves {drift:.5} m after the stop"
    );

    // Chunks come back: the loop stays stopped and commands nothing.
    rig.answer.store(true, Ordering::Relaxed);
    let mut servo_after = 0;
    rig.drive(60, |_, out, _| {
        servo_after += servo_position(out).is_some() as usize;
        assert_eq!(out.state, LoopState::Stopped);
    });
    assert_eq!(servo_after, 0);
}

#[test]
fn a_held_nudge_shifts_the_executed_path_by_the_filtered_offset() {
    let mut rig = Rig::new("nudge");
    rig.drive(190, |_, _, _| {});
    assert_eq!(rig.lp.core().state(), LoopState::Running);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut buf = [0u8; PACKET_LEN];
    let mut seq = 0u32;
    let addr = rig.nudge_addr;
    let mut send = |button: bool, z: f64| {
        seq += 1;
        NudgePacket {
            button,
            gripper_valid: false,
            sequence: seq,
            stamp_ns: monotonic_now_ns(),
            position: [0.0, 0.0, z],
            orientation: [1.0, 0.0, 0.0, 0.0],
            gripper: 0.0,
        }
        .encode(&mut buf);
        sock.send_to(&buf, addr).unwrap();
    };
    // Press with the device at rest, then move it 3 cm up and hold it there for 2 s.
    let mut k = 0;
    let mut last = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
    let (start, t0_ns) = (rig.start, rig.t0_ns);
    rig.drive(250, |now, out, actual| {
        if k % 3 == 0 {
            send(true, if k < 6 { 0.0 } else { 0.03 });
        }
        k += 1;
        let on_path = path_at(start, t0_ns, now).pose.position;
        last = (
            out.offset.translation,
            actual - on_path,
            servo_position(out).unwrap() - on_path,
        );
    });
    let (offset, executed_shift, commanded_shift) = last;
    assert!(
        (offset - Vector3::new(0.0, 0.0, 0.03)).norm() < 0.002,
        "filtered offset {offset:?}"
    );
    assert!(
        (commanded_shift - offset).norm() < 0.001,
        "command shifted by {commanded_shift:?}, offset {offset:?}"
    );
    assert!(
        (executed_shift - offset).norm() < 0.005,
        "executed path shifted by {executed_shift:?}, offset {offset:?}"
    );
    // Release: the offset decays back towards the identity.
    rig.drive(190, |_, out, _| last.0 = out.offset.translation);
    assert!(last.0.norm() < 0.005, "offset after release {:?}", last.0);
}

#[test]
fn loop_body_over_the_rtde_link_does_not_allocate() {
    let mut rig = Rig::new("alloc");
    // Warm-up: first chunk, seams, the publisher thread's queues.
    rig.drive(190, |_, _, _| {});
    assert_eq!(rig.lp.core().state(), LoopState::Running);
    let mut servoed = 0u32;
    let t_before = rig.lp.link().sample().timestamp;
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    rig.drive(250, |_, out, _| {
        servoed += matches!(out.command, Command::Servo { .. }) as u32;
    });
    COUNTING.with(|c| c.set(false));
    let n = ALLOCATIONS.with(|a| a.get());
    // The link really decoded new state packages (controller time moved on by about 2 s) and
    // sent servo commands meanwhile.
    let advanced = rig.lp.link().sample().timestamp - t_before;
    assert!(advanced > 1.5, "controller time advanced {advanced} s");
    assert!(servoed > 240, "servoed {servoed} of 250 cycles");
    assert_eq!(n, 0, "250 cycles over RTDE allocated {n} times");
}

/// Cycles a pacing needs to settle: the first cycle after a switch may still share a
/// controller cycle with the last command of the old phase.
const SETTLE_CYCLES: usize = 10;

/// Runs the loop's own `run_observed` for `seconds` (counting allocations on this thread)
/// and returns the allocations and every cycle's wake-up latency; the simulator's command
/// timing starts afresh after [`SETTLE_CYCLES`] cycles.
fn run_for(rig: &mut Rig, seconds: u64) -> (u64, Vec<u64>) {
    let stop = Arc::new(AtomicBool::new(false));
    let timer = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("stop-timer".into())
            .spawn(move || {
                std::thread::sleep(Duration::from_secs(seconds));
                stop.store(true, Ordering::Relaxed);
            })
            .expect("spawn stop-timer thread")
    };
    let mut latencies = Vec::with_capacity(200 * seconds as usize + 1_000);
    let server = &rig.server;
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    rig.lp.run_observed(&stop, |timing| {
        let wake = timing.wake_latency_ns;
        if latencies.len() == SETTLE_CYCLES {
            // The test's own bookkeeping, not the loop's: not counted.
            COUNTING.with(|c| c.set(false));
            server.reset_command_timing();
            COUNTING.with(|c| c.set(true));
        }
        if latencies.len() < latencies.capacity() {
            latencies.push(wake);
        }
    });
    COUNTING.with(|c| c.set(false));
    timer.join().unwrap();
    (ALLOCATIONS.with(|a| a.get()), latencies)
}

#[test]
fn paced_by_the_robot_every_controller_cycle_gets_one_command_and_nothing_allocates() {
    // The controller's clock runs 5 % fast: in 3 s a loop on its own timer slips 19 ms, more
    // than two cycles, against it (the second half of this test shows that it does).
    let fast = ServerConfig {
        clock_ppm: 50_000.0,
        ..ServerConfig::ephemeral()
    };
    let mut rig = Rig::with_server("robot-paced", fast.clone());
    assert_eq!(rig.lp.set_pacing(Pacing::Robot), Pacing::Robot);
    // As rt-loop runs by default: polling for the state just before it is due.
    rig.lp.set_spin(rt_loop::rt_setup::DEFAULT_SPIN_US);
    rig.drive(190, |_, _, _| {});
    assert_eq!(rig.lp.core().state(), LoopState::Running);
    let cycles_before = rig.lp.counters.cycles;
    let (allocations, latencies) = run_for(&mut rig, 3);
    let t = rig.server.command_timing();
    let c = rig.lp.counters;
    assert_eq!(
        allocations, 0,
        "the robot-paced loop allocated {allocations} times"
    );
    assert!(
        c.cycles - cycles_before > 300,
        "ran {} cycles",
        c.cycles - cycles_before
    );
    // Where the loop or the controller's own thread was late (a thread stalled on a shared
    // machine) a cycle may go without a command or get two; nothing else may cause either.
    let late = latencies
        .iter()
        .filter(|&&l| l > CONTROL_PERIOD_NS / 2)
        .count() as u64;
    let excused = late + c.state_timeouts + c.deadline_misses + t.late_cycles;
    assert!(
        t.missing + t.skipped <= 2 * excused,
        "robot-paced: {} ({late} late wake-ups, {} state timeouts, {} deadline misses)",
        t.line(),
        c.state_timeouts,
        c.deadline_misses
    );
    // Every wake-up was measured from a state package's arrival, so it is short, not the
    // 0–8 ms phase of a timer.
    let median = {
        let mut l = latencies.clone();
        l.sort_unstable();
        l[l.len() / 2]
    };
    assert!(
        median < 2_000_000,
        "median wake-up after the state {median} ns"
    );
    assert!(
        rig.lp.link().last_receive_ns().is_some(),
        "the kernel stamps received states"
    );
    drop(rig);

    // The same controller, the loop on its own timer: cycles without a new command appear.
    let mut rig = Rig::with_server("timer-paced", fast);
    assert_eq!(rig.lp.set_pacing(Pacing::Timer), Pacing::Timer);
    rig.drive(190, |_, _, _| {});
    let _ = run_for(&mut rig, 3);
    let t = rig.server.command_timing();
    assert!(
        t.missing >= 2,
        "timer-paced against a fast controller: {}",
        t.line()
    );
}
