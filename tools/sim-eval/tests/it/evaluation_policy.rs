//! The policy runner as a chunk source in a closed-loop rollout: a fixture policy package is
//! loaded, answers every request from the K = 2 observation history, its chunks (with their
//! x0 and ids) are accepted by the core and recorded, and the same seed repeats the episode.

use policy::fixture::{FixtureSize, write_policy};
use shm_types::episode::Episode;
use sim_eval::evaluation::recording::record_rollout;
use sim_eval::evaluation::{PolicyChunkSource, RolloutConfig};
use sim_eval::sim_world::WorldConfig;
use tabletop::task::{Placement, TaskGeometry, TaskKind};

#[test]
fn a_policy_package_drives_a_recorded_rollout() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let size = FixtureSize {
        points_per_frame: 32,
        cond_dim: 32,
        hidden_dim: 48,
        trunk_blocks: 1,
    };
    write_policy(&root.join("policy"), 1, size).unwrap();
    let mut src = PolicyChunkSource::load(&root.join("policy"), None, 1).unwrap();
    let id = src.runner().policy_id();
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let mut cfg = RolloutConfig::new(WorldConfig::new(g, Placement::at(0.0, -0.7), 4));
    cfg.max_duration_ns = 3_000_000_000;
    let mut run = |name: &str| {
        let (r, file) = record_rollout(&cfg, &mut src, None, &root.join(name), id, 0, &[]).unwrap();
        (r, Episode::read(&file).unwrap())
    };
    let (r, ep) = run("a.mcap");
    assert_eq!(r.source_errors, 0, "{r:?}");
    assert!(r.chunks >= 2, "{r:?}");
    assert_eq!(ep.chunks.len(), r.chunks as usize);
    for c in &ep.chunks {
        assert_eq!(c.policy_id, id);
        assert!(
            c.x0.iter().flatten().any(|v| *v != 0.0),
            "x0 is the drawn noise"
        );
        assert!(c.observation_stamp_ns <= c.start_stamp_ns);
    }
    // x0 differs from chunk to chunk, and the same seed draws the same.
    assert_ne!(ep.chunks[0].x0, ep.chunks[1].x0);
    let (r2, ep2) = run("b.mcap");
    assert_eq!(r, r2);
    assert_eq!(ep.chunks, ep2.chunks);
}
