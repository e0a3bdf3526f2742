//! What the inference tests share: the fixture policy with an open-gated adapter, and the
//! robot state and cloud fed to the serving core.

use inference::observation::ObservationHistory;
use policy::fixture::{FixtureSize, PolicyFixture, adapter_parts, write_policy};
use policy::package::{AdapterPackage, PolicyPackage};
use policy::{Adapter, Observation, PolicyRunner};
use shm_types::camera_to_inference::PointCloud;
use shm_types::header::Header;
use shm_types::rt_to_inference::RobotState;
use std::path::Path;

/// The measured TCP position every fed robot state carries, m.
pub(crate) const TCP: [f64; 3] = [0.5, 0.0, 0.3];

/// A fixture policy in `root/policy` and an adapter for it whose gate stays open in
/// `root/adapter`.
pub(crate) fn policy_and_open_adapter(root: &Path) -> PolicyFixture {
    let size = FixtureSize {
        points_per_frame: 32,
        cond_dim: 32,
        hidden_dim: 48,
        trunk_blocks: 1,
    };
    let fx = write_policy(&root.join("policy"), 1, size).unwrap();
    adapter_parts(&fx, 2, 1, 40.0)
        .write(&root.join("adapter"))
        .unwrap();
    fx
}

/// Feeds one robot state at [`TCP`] and one cloud of `points` points (the observation's,
/// spread slightly in z) stamped `t_ns`.
pub(crate) fn feed(h: &mut ObservationHistory, obs: &Observation, points: usize, t_ns: u64) {
    let mut cloud = PointCloud {
        header: Header::new(1, t_ns),
        count: points as u32,
        ..PointCloud::default()
    };
    for (i, p) in cloud.points.iter_mut().take(points).enumerate() {
        *p = obs.points[i % obs.points.len()];
        p[2] += (i as f32) * 1e-4;
    }
    let state = RobotState {
        header: Header::new(1, t_ns),
        tcp_pose: [TCP[0], TCP[1], TCP[2], 3.0, 0.1, 0.0],
        gripper: 0.5,
        ..RobotState::default()
    };
    h.push_state(&state);
    h.push_cloud(&cloud);
}

/// The fixture policy at `root` (see [`policy_and_open_adapter`]) and a runner of it with the
/// adapter installed.
pub(crate) fn adapted_runner(root: &Path) -> (PolicyPackage, PolicyRunner) {
    let pkg = PolicyPackage::load(&root.join("policy")).unwrap();
    let adapter = Adapter::new(
        &AdapterPackage::load(&root.join("adapter")).unwrap(),
        &pkg.manifest.dims,
        1,
    )
    .unwrap();
    let mut runner = PolicyRunner::new(&pkg, 1).unwrap();
    runner.swap_adapter(Some(adapter));
    (pkg, runner)
}
