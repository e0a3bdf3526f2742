//! The simulated-clock world's cycle does not allocate: arm, scene contact rules and camera
//! capture run on buffers made at construction (counting global allocator).

use shm_types::alloc_count::{CountingAllocator, thread_allocations};
use sim_eval::sim_world::{SimWorld, WorldConfig};
use tabletop::expert::{Style, home_pose, plan};
use tabletop::task::{Placement, TaskGeometry, TaskKind};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn world_cycles_with_camera_do_not_allocate() {
    // The counter sees this thread's allocations.
    let t = thread_allocations();
    let probe = std::hint::black_box(vec![1u8; 64]);
    assert!(thread_allocations() > t && probe.len() == 64);
    for kind in TaskKind::ALL {
        let g = TaskGeometry::paper(kind);
        let p = Placement::at(0.01, -0.72);
        let traj = plan(&g, &p, &home_pose(), &Style::nominal());
        let commands: Vec<_> = (1..=(traj.duration() / 0.008) as u64)
            .map(|k| traj.sample(k as f64 * 0.008))
            .collect();
        let mut world = SimWorld::new(WorldConfig::new(g, p, 1));
        let before = thread_allocations();
        let mut captured = 0;
        for c in &commands {
            captured += usize::from(world.step(c).captured);
        }
        let after = thread_allocations();
        assert!(captured > 50);
        assert!(world.scene().judge().success, "{}", kind.name());
        assert_eq!(
            after - before,
            0,
            "{}: {} allocations in the loop",
            kind.name(),
            after - before
        );
    }
}
