//! The live scene on iceoryx2: it follows the robot through `robot_state` and publishes the
//! depth camera's point clouds on `point_cloud` ([`serve`]), around the sans-IO
//! [`tabletop::live::LiveScene`].

use iceoryx2::prelude::*;
use shm_types::camera_to_inference::PointCloud;
use shm_types::rt_to_inference::RobotState;
use shm_types::services;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tabletop::live::LiveScene;

/// Full iceoryx2 service name of `service` under `prefix`.
pub fn name(prefix: &str, service: &str) -> anyhow::Result<ServiceName> {
    let full = services::scoped(prefix, service);
    full.as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("service name {full}: {e:?}"))
}

/// The scene's two iceoryx2 ports: `robot_state` in, `point_cloud` out (under a prefix).
pub struct ScenePorts {
    states: iceoryx2::port::subscriber::Subscriber<ipc::Service, RobotState, ()>,
    clouds: iceoryx2::port::publisher::Publisher<ipc::Service, PointCloud, ()>,
}

impl ScenePorts {
    /// Opens (or creates) both services under `prefix` on `node`.
    pub fn open(node: &Node<ipc::Service>, prefix: &str) -> anyhow::Result<Self> {
        let states = node
            .service_builder(&name(prefix, services::ROBOT_STATE)?)
            .publish_subscribe::<RobotState>()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("robot_state service: {e:?}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("robot_state subscriber: {e:?}"))?;
        let clouds = node
            .service_builder(&name(prefix, services::POINT_CLOUD)?)
            .publish_subscribe::<PointCloud>()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("point_cloud service: {e:?}"))?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("point_cloud publisher: {e:?}"))?;
        Ok(Self { states, clouds })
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
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))?;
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
