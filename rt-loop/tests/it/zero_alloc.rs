//! A counting global allocator proves that, after warm-up, the core and the process loop body
//! (robot link, nudge socket and intake, filter, interpolation, iceoryx2 receive and publish,
//! record queue push, the warm-up before each cycle) make no allocation in 10 000 cycles.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};

use crate::common::{PerfectRobot, ScriptedInference, T0, chunk_for, path};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rt_loop::control_core::{Command, ControlCore, CoreConfig, CycleInput};
use rt_loop::control_loop::ControlLoop;
use rt_loop::nudge_input::NudgeInput;
use rt_loop::nudge_packet::{NudgePacket, NudgeSample, PACKET_LEN};
use rt_loop::ports::LoopPorts;
use rt_loop::recorder::{RecordSink, new_queue};
use rt_loop::robot_link::{LinkError, RobotLink};
use shm_types::dims::CONTROL_PERIOD_NS;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts on the side.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn note() {
    let _ = COUNTING.try_with(|c| {
        if c.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(|a| a.get()))
}

#[test]
fn the_counter_counts() {
    let (_, n) = count(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(n, 1);
}

#[test]
fn core_cycles_do_not_allocate() {
    core_cycles_do_not_allocate_with(0.0);
}

#[test]
fn paced_core_cycles_do_not_allocate() {
    // 5 % of the envelope's 0.25 m/s is below the path's 15 mm/s: the clock is paced.
    core_cycles_do_not_allocate_with(0.05);
}

fn core_cycles_do_not_allocate_with(pace_fraction: f64) {
    let robot0 = PerfectRobot::at(&path(T0), T0);
    let mut robot = robot0;
    let mut config = CoreConfig::default();
    config.schedule.pace_fraction = pace_fraction;
    let mut core = ControlCore::new(config, &robot.feedback, T0, 1);
    let mut inference = ScriptedInference::new(150_000_000);
    let mut now = T0;
    let q = nalgebra::UnitQuaternion::identity();
    let mut run = |cycles: usize, now: &mut u64| {
        for i in 0..cycles {
            *now += CONTROL_PERIOD_NS;
            let chunk = inference.poll(*now);
            // Press, hold and release the nudge button every few seconds.
            let held = (i / 400) % 2 == 1;
            let nudge = NudgeSample {
                received_ns: *now,
                button: held,
                position: nalgebra::Vector3::new(0.0, 0.01 * (i % 400) as f64 / 400.0, 0.0),
                rotation: q,
                gripper: held.then_some(0.5),
            };
            let out = core.step(&CycleInput {
                now_ns: *now,
                robot: &robot.feedback,
                nudge: Some(&nudge),
                chunk: chunk.as_ref(),
            });
            if let Some(r) = &out.request {
                inference.request(r, *now);
            }
            assert!(matches!(out.command, Command::Servo { .. }));
            robot.apply(&out.command, *now);
        }
    };
    run(2_000, &mut now);
    let ((), n) = count(|| run(10_000, &mut now));
    assert_eq!(n, 0, "core allocated {n} times in 10 000 cycles");
    if pace_fraction > 0.0 {
        assert!(core.schedule().paced > 1_000, "{}", core.schedule().paced);
    }
}

/// A robot link that round-trips every state and command through fixed buffers, as a wire
/// link does, over a perfect robot.
struct LoopbackLink {
    robot: PerfectRobot,
    now: std::rc::Rc<Cell<u64>>,
    wire: [u8; 512],
}

impl RobotLink for LoopbackLink {
    fn poll_state(&mut self, out: &mut RobotState) -> Result<bool, LinkError> {
        let mut s = RobotState {
            header: Header::new(0, self.now.get()),
            tcp_pose: self.robot.feedback.tcp_pose.to_rtde(),
            gripper: self.robot.feedback.gripper,
            robot_mode: self.robot.feedback.robot_mode,
            safety_mode: self.robot.feedback.safety_mode,
            ..RobotState::default()
        };
        for (i, v) in s.tcp_pose.iter().enumerate() {
            self.wire[8 * i..8 * i + 8].copy_from_slice(&v.to_be_bytes());
        }
        for i in 0..6 {
            s.tcp_pose[i] = f64::from_be_bytes(self.wire[8 * i..8 * i + 8].try_into().unwrap());
        }
        *out = s;
        Ok(true)
    }

    fn send(&mut self, command: &Command) -> Result<(), LinkError> {
        self.robot.apply(command, self.now.get());
        Ok(())
    }
}

/// The loop's peers in this test: an inference stand-in over iceoryx2 (answers chunk
/// requests, reads the published robot states) and a nudge device over UDP.
struct Peers {
    _node: Node<ipc::Service>,
    requests: Subscriber<ipc::Service, ChunkRequest, ()>,
    chunks: Publisher<ipc::Service, ActionChunk, ()>,
    states: Subscriber<ipc::Service, RobotState, ()>,
    sender: UdpSocket,
    nudge_addr: SocketAddr,
    packet: [u8; PACKET_LEN],
    seq: u32,
}

impl Peers {
    /// Opens the loop's services under `prefix` from the other side and a UDP socket that
    /// sends to `nudge_addr`.
    fn open(prefix: &str, nudge_addr: SocketAddr) -> Self {
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let name = |n: &str| -> ServiceName {
            shm_types::services::scoped(prefix, n)
                .as_str()
                .try_into()
                .unwrap()
        };
        let requests = node
            .service_builder(&name(shm_types::services::CHUNK_REQUEST))
            .publish_subscribe::<ChunkRequest>()
            .open_or_create()
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let chunks = node
            .service_builder(&name(shm_types::services::ACTION_CHUNK))
            .publish_subscribe::<ActionChunk>()
            .open_or_create()
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let states = node
            .service_builder(&name(shm_types::services::ROBOT_STATE))
            .publish_subscribe::<RobotState>()
            .open_or_create()
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            requests,
            chunks,
            states,
            sender: UdpSocket::bind("127.0.0.1:0").unwrap(),
            nudge_addr,
            packet: [0u8; PACKET_LEN],
            seq: 0,
        }
    }

    /// Answers the request the loop published (it reaches the service through the publisher
    /// thread) with a chunk, waiting up to 2 s for it.
    fn answer_request(&mut self) {
        let give_up = std::time::Instant::now() + std::time::Duration::from_secs(2);
        loop {
            if let Ok(Some(r)) = self.requests.receive() {
                self.chunks
                    .send_copy(chunk_for(r.payload(), nalgebra::Vector3::zeros(), 2))
                    .unwrap();
                return;
            }
            assert!(
                std::time::Instant::now() < give_up,
                "request never published"
            );
            std::thread::yield_now();
        }
    }

    /// Sends the nudge packet of cycle `i`: the button pressed and released every 300 cycles,
    /// the position ramping while it is.
    fn send_nudge(&mut self, i: usize, stamp_ns: u64) {
        self.seq += 1;
        NudgePacket {
            button: (i / 300) % 2 == 1,
            gripper_valid: false,
            sequence: self.seq,
            stamp_ns,
            position: [0.0, 0.0, 0.001 * (i % 300) as f64 / 300.0],
            orientation: [1.0, 0.0, 0.0, 0.0],
            gripper: 0.0,
        }
        .encode(&mut self.packet);
        self.sender.send_to(&self.packet, self.nudge_addr).unwrap();
    }

    /// Sequence number of the newest robot state published (0 when none).
    fn newest_state_seq(&self) -> u64 {
        let mut newest = 0;
        while let Ok(Some(s)) = self.states.receive() {
            newest = s.payload().header.seq;
        }
        newest
    }
}

#[test]
fn process_loop_body_does_not_allocate() {
    let prefix = format!("zero-alloc-{}", std::process::id());
    let now = std::rc::Rc::new(Cell::new(shm_types::clock::monotonic_now_ns()));
    let link = LoopbackLink {
        robot: PerfectRobot::at(&path(now.get()), now.get()),
        now: now.clone(),
        wire: [0; 512],
    };
    let ports = LoopPorts::open(&prefix).expect("ports");
    let nudge = NudgeInput::bind("127.0.0.1:0".parse().unwrap()).expect("bind");
    let nudge_addr = nudge.local_addr().unwrap();
    let mut queue = new_queue();
    let (producer, mut consumer) = queue.split();
    let mut lp = ControlLoop::new(
        CoreConfig::default(),
        link,
        Some(ports),
        Some(nudge),
        Some(RecordSink::new(producer)),
        1,
        1_000_000_000,
    )
    .expect("loop");

    // The other side: an inference stand-in over iceoryx2 and a nudge sender over UDP.
    let mut peers = Peers::open(&prefix, nudge_addr);
    let mut waiting_for_request = false;

    let mut run_cycles = |lp: &mut ControlLoop<'_, LoopbackLink>, cycles: usize, counted: bool| {
        let mut allocations = 0;
        for i in 0..cycles {
            now.set(now.get() + CONTROL_PERIOD_NS);
            // Peer side (not counted): answer the request of the last cycle, send a nudge
            // packet.
            if waiting_for_request {
                peers.answer_request();
                waiting_for_request = false;
            }
            peers.send_nudge(i, now.get());
            // Loop side (counted).
            let t = now.get();
            // The warm-up the loop runs before a cycle is due, then the cycle.
            let body = |lp: &mut ControlLoop<'_, LoopbackLink>| {
                lp.warm_up(t);
                lp.cycle(t)
            };
            let (out, n) = if counted {
                count(|| body(lp))
            } else {
                (body(lp), 0)
            };
            allocations += n;
            waiting_for_request = out.request.is_some();
            assert!(
                matches!(out.command, Command::Servo { .. }),
                "{:?}",
                out.stop_reason
            );
            // Recorder side (not counted): keep the queue from filling.
            while consumer.dequeue().is_some() {}
        }
        allocations
    };
    run_cycles(&mut lp, 2_000, false);
    let n = run_cycles(&mut lp, 10_000, true);
    assert_eq!(n, 0, "loop body allocated {n} times in 10 000 cycles");
    assert!(
        lp.counters.chunks_received > 50,
        "chunks {}",
        lp.counters.chunks_received
    );
    assert!(lp.intake().accepted > 10_000);
    assert_eq!(lp.counters.warm_ups, 12_000);
    assert_eq!(lp.recorder_drops(), 0);
    // The robot state went out through the publisher thread.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let newest = peers.newest_state_seq();
    // (This test runs cycles far faster than 125 Hz, so the queue may drop some states.)
    assert!(newest >= 10_000, "newest robot state seq {newest}");
}
