//! The scene in the real-time stack, sans-IO: it follows live robot states and captures the
//! depth camera's point cloud on a fixed period (10–30 Hz), time passed in. The iceoryx2 edge
//! around it (robot states in, clouds out) is the demo's `scene_service`.

use crate::camera::{CameraConfig, DepthCamera};
use crate::contact::Body;
use crate::scene::Scene;
use crate::task::{Placement, TaskGeometry};
use shm_types::camera_to_inference::PointCloud;
use shm_types::header::Header;
use shm_types::pose::Pose;
use shm_types::rt_to_inference::RobotState;

/// Lowest and highest publication rate, Hz.
pub const RATE_RANGE_HZ: (f64, f64) = (10.0, 30.0);

/// The scene following live robot states, capturing at a fixed period.
pub struct LiveScene {
    scene: Scene,
    camera: DepthCamera,
    cloud: Box<PointCloud>,
    period_ns: u64,
    next_ns: Option<u64>,
    seq: u64,
    /// Robot states dropped (another layout, non-finite pose).
    pub rejected: u64,
}

impl LiveScene {
    /// A scene of the task at `placement`, publishing at `rate_hz` (clamped to 10–30 Hz).
    pub fn new(
        geometry: TaskGeometry,
        placement: Placement,
        camera: CameraConfig,
        rate_hz: f64,
        seed: u64,
    ) -> Self {
        let rate = rate_hz.clamp(RATE_RANGE_HZ.0, RATE_RANGE_HZ.1);
        Self {
            scene: Scene::new(geometry, placement),
            camera: DepthCamera::new(camera, seed),
            cloud: Box::default(),
            period_ns: (1e9 / rate) as u64,
            next_ns: None,
            seq: 0,
            rejected: 0,
        }
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Feed one robot state received at `now_ns`.
    pub fn on_robot_state(&mut self, s: &RobotState, now_ns: u64) {
        let pose = Pose::from_rtde(&s.tcp_pose);
        if !s.header.is_current() || !pose.is_finite() || !s.gripper.is_finite() {
            self.rejected += 1;
            return;
        }
        self.scene.step(&pose, s.gripper, now_ns);
    }

    /// The next cloud when one is due at `now_ns` (stamped `now_ns`), else `None`.
    pub fn poll(&mut self, now_ns: u64) -> Option<&PointCloud> {
        let next = *self.next_ns.get_or_insert(now_ns);
        if now_ns < next {
            return None;
        }
        // Keep the fixed grid; skip missed slots instead of bursting.
        let mut n = next + self.period_ns;
        while n <= now_ns {
            n += self.period_ns;
        }
        self.next_ns = Some(n);
        let mut bodies = [*self.scene.object(); 16];
        let mut k = 1;
        for b in self.scene.fixtures().copied().chain(
            self.scene
                .gripper_solids()
                .map(|(shape, pose)| Body { shape, pose }),
        ) {
            if k < bodies.len() {
                bodies[k] = b;
                k += 1;
            }
        }
        self.camera.capture(&bodies[..k], &mut self.cloud);
        self.seq += 1;
        self.cloud.header = Header::new(self.seq, now_ns);
        Some(&self.cloud)
    }
}
