//! The live scene on iceoryx2: it follows the robot through `robot_state` and publishes the
//! depth camera's point clouds on `point_cloud` ([`serve`]), around the sans-IO
//! [`tabletop::live::LiveScene`].

use shm_types::bus::{self, BusError, BusNode, Publisher, Signals, Subscriber};
use shm_types::camera_to_inference::PointCloud;
use shm_types::rt_to_inference::RobotState;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tabletop::live::LiveScene;

/// The scene's two iceoryx2 ports: `robot_state` in, `point_cloud` out (under a prefix).
pub struct ScenePorts {
    states: Subscriber<RobotState>,
    clouds: Publisher<PointCloud>,
}

impl ScenePorts {
    /// Opens (or creates) both services under `prefix` on `node`.
    pub fn open(node: &BusNode, prefix: &str) -> Result<Self, BusError> {
        Ok(Self {
            states: bus::ROBOT_STATE.subscriber(node, prefix)?,
            clouds: bus::POINT_CLOUD.publisher(node, prefix)?,
        })
    }

    /// Feeds every pending robot state to the scene, then publishes a cloud if one is due.
    /// Returns whether a cloud was published.
    pub fn pump(&mut self, live: &mut LiveScene, now_ns: u64) -> anyhow::Result<bool> {
        while let Some(sample) = self
            .states
            .receive()
            .map_err(|e| anyhow::anyhow!("robot_state receive: {e:?}"))?
        {
            live.on_robot_state(&sample, now_ns);
        }
        let Some(cloud) = live.poll(now_ns) else {
            return Ok(false);
        };
        let sample = self
            .clouds
            .loan_uninit()
            .map_err(|e| anyhow::anyhow!("point_cloud loan: {e:?}"))?;
        sample
            .write_payload(*cloud)
            .send()
            .map_err(|e| anyhow::anyhow!("point_cloud send: {e:?}"))?;
        Ok(true)
    }
}

/// Serve until `stop` is set: subscribe `robot_state`, publish `point_cloud` (under `prefix`).
/// Returns the number of clouds published.
pub fn serve(mut live: LiveScene, prefix: &str, stop: &AtomicBool) -> anyhow::Result<u64> {
    let node = bus::node(Signals::Handled)?;
    let mut ports = ScenePorts::open(&node, prefix)?;
    let mut published = 0;
    while !stop.load(Ordering::Relaxed) {
        let now = shm_types::clock::monotonic_now_ns();
        if ports.pump(&mut live, now)? {
            published += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(published)
}
