//! The tabletop world of a rollout, live: the scene follows rt-loop's `robot_state`, its
//! depth camera publishes `point_cloud`, and the scripted teacher watches the scene and sends
//! nudge packets over UDP to rt-loop as a VR controller would. It runs on a thread of the demo,
//! which resets it between rollouts and reads the outcome from it.

use super::story::EpisodeWorld;
use crate::scene_service::ScenePorts;
use shm_types::episode::Outcome;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tabletop::camera::CameraConfig;
use tabletop::live::LiveScene;
use tabletop::task::{Placement, TaskGeometry, TaskKind};
use tabletop::teacher::{Teacher, TeacherConfig};

/// The live world: one thread per rollout.
pub struct LiveWorld {
    task: TaskKind,
    prefix: String,
    nudge_to: SocketAddr,
    running: Option<Running>,
    success: Arc<AtomicBool>,
    presses: Arc<AtomicU32>,
}

struct Running {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<anyhow::Result<bool>>,
}

struct Shared {
    stop: Arc<AtomicBool>,
    success: Arc<AtomicBool>,
    presses: Arc<AtomicU32>,
}

fn serve(
    mut live: LiveScene,
    mut teacher: Option<Teacher>,
    prefix: &str,
    nudge_to: SocketAddr,
    shared: Shared,
) -> anyhow::Result<bool> {
    let node = shm_types::bus::node(shm_types::bus::Signals::Ignored)?;
    let mut ports = ScenePorts::open(&node, prefix)?;
    let udp = UdpSocket::bind("127.0.0.1:0")?;
    while !shared.stop.load(Ordering::Relaxed) {
        let now = shm_types::clock::monotonic_now_ns();
        // Clouds from the start (the scene begins with the gripper at home), so inference has
        // an observation for rt-loop's very first chunk request.
        ports.pump(&mut live, now)?;
        if let Some(t) = teacher.as_mut() {
            if let Some(d) = t.step(now, live.scene()) {
                // A lost datagram is what a real device's link does too; rt-loop's filter
                // treats a silent device as released.
                let _ = udp.send_to(&d.to_packet(), nudge_to);
            }
            shared.presses.store(t.presses(), Ordering::Relaxed);
        }
        shared
            .success
            .store(live.scene().judge().success, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(live.scene().judge().success)
}

impl LiveWorld {
    /// A world for `task` under the run's service prefix, nudging rt-loop at `nudge_to`.
    pub fn new(task: TaskKind, prefix: &str, nudge_to: SocketAddr) -> Self {
        Self {
            task,
            prefix: prefix.to_owned(),
            nudge_to,
            running: None,
            success: Arc::new(AtomicBool::new(false)),
            presses: Arc::new(AtomicU32::new(0)),
        }
    }
}

impl EpisodeWorld for LiveWorld {
    fn begin(&mut self, xy: [f64; 2], teacher: bool, seed: u64) -> anyhow::Result<()> {
        if self.running.is_some() {
            self.end()?;
        }
        self.success.store(false, Ordering::Relaxed);
        self.presses.store(0, Ordering::Relaxed);
        let live = LiveScene::new(
            TaskGeometry::paper(self.task),
            Placement::at(xy[0], xy[1]),
            CameraConfig::default(),
            15.0,
            seed,
        );
        let teacher = teacher.then(|| Teacher::new(TeacherConfig::default(), seed));
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Shared {
            stop: stop.clone(),
            success: self.success.clone(),
            presses: self.presses.clone(),
        };
        let prefix = self.prefix.clone();
        let to = self.nudge_to;
        let handle = std::thread::Builder::new()
            .name("world".into())
            .spawn(move || serve(live, teacher, &prefix, to, shared))?;
        self.running = Some(Running { stop, handle });
        Ok(())
    }

    fn success_now(&self) -> bool {
        self.success.load(Ordering::Relaxed)
    }

    fn presses(&self) -> u32 {
        self.presses.load(Ordering::Relaxed)
    }

    fn end(&mut self) -> anyhow::Result<Outcome> {
        let Some(r) = self.running.take() else {
            return Ok(Outcome::Aborted);
        };
        r.stop.store(true, Ordering::Relaxed);
        let success = r
            .handle
            .join()
            .map_err(|_| anyhow::anyhow!("world thread panicked"))??;
        Ok(if success {
            Outcome::Success
        } else {
            Outcome::Failure
        })
    }
}
