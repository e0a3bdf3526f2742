//! Pieces of the jitter benchmark: a CPU load on the other core, `cyclictest` run alongside at
//! the same priority and period, and the percentile summary of both.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

pub use rt_loop::cyclictest::{LatencySummary, TABLE_HEADER, parse_cyclictest, spawn_cyclictest};
pub use shm_types::clock::thread_cpu_ns;

/// A busy load: `threads` spinning threads (floating point and memory traffic), pinned to
/// `cpu` when given, until dropped.
pub struct CpuLoad {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl CpuLoad {
    /// Starts the load.
    pub fn start(threads: usize, cpu: Option<usize>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..threads)
            .map(|i| {
                let stop = stop.clone();
                std::thread::Builder::new()
                    .name(format!("cpu-load-{i}"))
                    .spawn(move || spin(i, cpu, &stop))
                    .expect("spawn cpu-load thread")
            })
            .collect();
        Self { stop, threads }
    }
}

/// One thread of [`CpuLoad`] (the `i`th): pinned to `cpu` when given, it churns an 8 MB
/// buffer until `stop`.
fn spin(i: usize, cpu: Option<usize>, stop: &AtomicBool) {
    if let Some(cpu) = cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes in it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
    }
    let mut buf = vec![1.0f64 + i as f64; 1 << 20];
    let mut k = 0usize;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..4096 {
            let j = (k.wrapping_mul(2654435761)) & (buf.len() - 1);
            buf[j] = buf[j].mul_add(1.000001, 1e-9).sqrt() + 1.0;
            k += 1;
        }
    }
    std::hint::black_box(&buf);
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A robot model for the benchmark: the TCP follows the servo target as a first-order lag
/// (time constant `tau_s`), stamped with the local clock; always in normal mode.
#[derive(Clone, Debug)]
pub struct ModelRobotLink {
    state: shm_types::rt_to_inference::RobotState,
    target: [f64; 6],
    last_ns: u64,
    tau_s: f64,
}

impl ModelRobotLink {
    /// A robot at `tcp_pose` (RTDE form).
    pub fn new(tcp_pose: [f64; 6], tau_s: f64) -> Self {
        let state = shm_types::rt_to_inference::RobotState {
            tcp_pose,
            target_tcp_pose: tcp_pose,
            gripper: 1.0,
            robot_mode: rt_loop::control_core::ROBOT_MODE_RUNNING,
            safety_mode: rt_loop::control_core::SAFETY_MODE_NORMAL,
            flags: shm_types::rt_to_inference::FLAG_SCRIPT_RUNNING,
            ..Default::default()
        };
        Self {
            state,
            target: tcp_pose,
            last_ns: shm_types::clock::monotonic_now_ns(),
            tau_s,
        }
    }
}

impl rt_loop::robot_link::RobotLink for ModelRobotLink {
    fn poll_state(
        &mut self,
        out: &mut shm_types::rt_to_inference::RobotState,
    ) -> Result<bool, rt_loop::robot_link::LinkError> {
        let now = shm_types::clock::monotonic_now_ns();
        let dt = now.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = now;
        let k = 1.0 - (-dt / self.tau_s).exp();
        let from = shm_types::Pose::from_rtde(&self.state.tcp_pose);
        let to = shm_types::Pose::from_rtde(&self.target);
        self.state.tcp_pose = shm_types::interpolation::interpolate_pose(&from, &to, k).to_rtde();
        self.state.target_tcp_pose = self.target;
        self.state.header.stamp_ns = now;
        self.state.controller_time_s += dt;
        *out = self.state;
        Ok(true)
    }

    fn send(
        &mut self,
        command: &rt_loop::control_core::Command,
    ) -> Result<(), rt_loop::robot_link::LinkError> {
        if let rt_loop::control_core::Command::Servo { pose, gripper } = command {
            self.target = pose.to_rtde();
            self.state.gripper = *gripper;
        }
        Ok(())
    }
}

/// The benchmark's chunk source: answers every `chunk_request` under `prefix` after
/// `latency`, with actions along a horizontal circle (radius 5 cm, 0.3 rad/s) around
/// `center`, until `stop`.
pub fn run_chunk_source(
    prefix: &str,
    center: [f64; 3],
    latency: std::time::Duration,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<u64> {
    let t0 = shm_types::clock::monotonic_now_ns();
    let pose_at = move |t_ns: u64| {
        let t = t_ns.saturating_sub(t0) as f64 * 1e-9;
        let w = 0.3;
        let p = [
            center[0] + 0.05 * (w * t).sin(),
            center[1] + 0.05 * (w * t).cos() - 0.05,
            center[2],
        ];
        let rotation = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            std::f64::consts::PI,
        );
        shm_types::Action::new(
            shm_types::Pose::new(nalgebra::Vector3::from(p), rotation),
            1.0,
        )
    };
    let answer = AtomicBool::new(true);
    serve_chunks(prefix, latency, &stop, &answer, pose_at)
}

/// A scripted chunk source (stand-in for the inference process): answers every
/// `chunk_request` under `prefix` after `latency` with the actions `path(t)` at the chunk's
/// action times, while `answer` is raised (requests that come while it is lowered are
/// dropped, as by a dead inference process), until `stop`. Returns the chunks sent.
pub fn serve_chunks(
    prefix: &str,
    latency: std::time::Duration,
    stop: &AtomicBool,
    answer: &AtomicBool,
    path: impl Fn(u64) -> shm_types::Action,
) -> anyhow::Result<u64> {
    use shm_types::bus::{self, Signals};
    use shm_types::dims::{ACTION_PERIOD_NS, H_PRED};
    use shm_types::inference_to_rt::{ActionChunk, WireAction};
    let node = bus::node(Signals::Handled)?;
    let requests = bus::CHUNK_REQUEST.subscriber(&node, prefix)?;
    let chunks = bus::ACTION_CHUNK.publisher(&node, prefix)?;
    let mut answered = 0;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some(r)) = requests.receive() {
            let r = *r.payload();
            if !answer.load(Ordering::Relaxed) {
                continue;
            }
            std::thread::sleep(latency);
            let mut c = ActionChunk {
                header: shm_types::Header::new(r.request_seq, shm_types::clock::monotonic_now_ns()),
                request_seq: r.request_seq,
                start_stamp_ns: r.start_stamp_ns,
                observation_stamp_ns: r.observation_stamp_ns,
                ..ActionChunk::default()
            };
            for k in 0..H_PRED {
                c.actions[k] =
                    WireAction::from_action(&path(r.start_stamp_ns + k as u64 * ACTION_PERIOD_NS));
            }
            chunks.send_copy(c).map_err(|e| anyhow::anyhow!("{e:?}"))?;
            answered += 1;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    Ok(answered)
}
