//! The simulated-clock world: the UR10 controller physics, the scene and the depth camera
//! stepped together in one process, as fast as the CPU allows, deterministic for a seed.
//!
//! One [`SimWorld::step`] is one 8 ms control cycle: the command goes to the arm as one
//! `servoj` (inverse kinematics, tracking lag, joint limits, protective stops: the same
//! [`ur_sim::arm::Arm`] the RTDE simulator runs), the arm moves for 8 ms, the scene
//! steps with the measured TCP (the flange pose: the scene's gripper is modelled about it)
//! and gripper, and every camera period (100 ms by default, the policy's observation rate)
//! the camera captures a point cloud.

mod arm;
mod demos;

pub use arm::{ArmSettings, ArmStartError, WorldArm, start_joints};
pub use demos::{
    DemoRun, SETTLE_NS, config_hash, record_demonstrations, record_spread_demonstrations,
    run_expert,
};

use shm_types::action::Action;
use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::{ACTION_PERIOD_NS, CONTROL_PERIOD_NS};
use shm_types::header::Header;
use tabletop::camera::{CameraConfig, DepthCamera};
use tabletop::contact::Body;
use tabletop::expert::home_pose;
use tabletop::scene::{Scene, StepEvents};
use tabletop::task::{Placement, TaskGeometry};
use ur_sim::arm::Fault;

/// Everything that defines an episode's world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldConfig {
    /// The task and its geometry.
    pub geometry: TaskGeometry,
    /// Where the object starts.
    pub placement: Placement,
    /// The camera.
    pub camera: CameraConfig,
    /// Whether the camera runs (off for runs that need no observations).
    pub camera_on: bool,
    /// Camera period, ns.
    pub camera_period_ns: u64,
    /// Arm settings.
    pub arm: ArmSettings,
    /// Seed of all randomness (camera noise, the expert's variety).
    pub seed: u64,
}

impl WorldConfig {
    /// The defaults for a task at a placement.
    pub fn new(geometry: TaskGeometry, placement: Placement, seed: u64) -> Self {
        Self {
            geometry,
            placement,
            camera: CameraConfig::default(),
            camera_on: true,
            camera_period_ns: ACTION_PERIOD_NS,
            arm: ArmSettings::default(),
            seed,
        }
    }
}

/// A sub-seed for stream `stream` of seed `seed` (splitmix64), so each consumer of randomness
/// draws independently of the others.
pub fn sub_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed.wrapping_add(stream.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What one control cycle produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WorldStep {
    /// Scene events of the cycle.
    pub events: StepEvents,
    /// Whether the camera captured a new point cloud this cycle.
    pub captured: bool,
    /// The protective stop this cycle's command caused, if any.
    pub fault: Option<Fault>,
}

/// Arm, scene and camera on one simulated clock.
pub struct SimWorld {
    cfg: WorldConfig,
    now_ns: u64,
    arm: WorldArm,
    scene: Scene,
    camera: DepthCamera,
    cloud: Box<PointCloud>,
    cloud_seq: u64,
    next_capture_ns: u64,
}

impl SimWorld {
    /// A world at t = 0 with the arm at rest at the home pose, gripper open, and a first point
    /// cloud.
    pub fn new(cfg: WorldConfig) -> Self {
        // The home pose is a fixed, reachable pose; the arm's own tests cover it.
        let arm = WorldArm::new(cfg.arm, &home_pose()).expect("the home pose is reachable");
        let mut w = Self {
            now_ns: 0,
            arm,
            scene: Scene::new(cfg.geometry, cfg.placement),
            camera: DepthCamera::new(cfg.camera, sub_seed(cfg.seed, 1)),
            cloud: Box::default(),
            cloud_seq: 0,
            next_capture_ns: 0,
            cfg,
        };
        w.scene.step(w.arm.tcp(), w.arm.gripper(), 0);
        if cfg.camera_on {
            w.capture();
        }
        w
    }

    /// The configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// Simulated time, ns.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The arm.
    pub fn arm(&self) -> &WorldArm {
        &self.arm
    }

    /// The newest point cloud (header stamp = capture time).
    pub fn point_cloud(&self) -> &PointCloud {
        &self.cloud
    }

    /// Proprioception as a policy-space vector: measured TCP pose and gripper opening.
    pub fn proprio(&self) -> [f32; 10] {
        Action::new(*self.arm.tcp(), self.arm.gripper()).to_policy()
    }

    /// Capture a point cloud now (also done automatically every camera period).
    pub fn capture(&mut self) -> &PointCloud {
        let mut bodies = [*self.scene.object(); 16];
        let mut n = 1;
        for f in self.scene.fixtures() {
            if n < bodies.len() {
                bodies[n] = *f;
                n += 1;
            }
        }
        for (shape, pose) in self.scene.gripper_solids() {
            if n < bodies.len() {
                bodies[n] = Body { shape, pose };
                n += 1;
            }
        }
        self.camera.capture(&bodies[..n], &mut self.cloud);
        self.cloud_seq += 1;
        self.cloud.header = Header::new(self.cloud_seq, self.now_ns);
        // On a fixed grid of camera periods (the first control cycle at or after each).
        while self.next_capture_ns <= self.now_ns {
            self.next_capture_ns += self.cfg.camera_period_ns.max(1);
        }
        &self.cloud
    }

    /// One control cycle with `command` (one servoj and gripper command).
    pub fn step(&mut self, command: &Action) -> WorldStep {
        let fault = self.arm.step(command, CONTROL_PERIOD_NS as f64 * 1e-9);
        self.advance(fault)
    }

    /// One control cycle in which the arm is told to stop (`stopj`) instead of servoing.
    pub fn step_stop(&mut self) -> WorldStep {
        self.arm.stop(CONTROL_PERIOD_NS as f64 * 1e-9);
        self.advance(None)
    }

    /// One control cycle in which nothing is sent (the arm keeps its last servo target).
    pub fn step_idle(&mut self) -> WorldStep {
        self.arm.idle(CONTROL_PERIOD_NS as f64 * 1e-9);
        self.advance(None)
    }

    fn advance(&mut self, fault: Option<Fault>) -> WorldStep {
        self.now_ns += CONTROL_PERIOD_NS;
        let events = self
            .scene
            .step(self.arm.tcp(), self.arm.gripper(), self.now_ns);
        let captured = self.cfg.camera_on && self.now_ns >= self.next_capture_ns;
        if captured {
            self.capture();
        }
        WorldStep {
            events,
            captured,
            fault,
        }
    }
}
