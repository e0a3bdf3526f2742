//! The same seed gives the same episode, bit for bit; another seed a different one.

use shm_types::episode::Episode;
use sim_eval::sim_world::record_demonstrations;
use tabletop::task::{TaskGeometry, TaskKind};

#[test]
fn same_seed_same_episode_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let g = TaskGeometry::paper(TaskKind::Insertion);
    let a = record_demonstrations(g, 1, 42, &dir.join("a")).unwrap();
    let b = record_demonstrations(g, 1, 42, &dir.join("b")).unwrap();
    let c = record_demonstrations(g, 1, 43, &dir.join("c")).unwrap();
    let (ea, eb, ec) = (
        Episode::read(&a[0]).unwrap(),
        Episode::read(&b[0]).unwrap(),
        Episode::read(&c[0]).unwrap(),
    );
    assert!(!ea.observations.is_empty());
    assert_eq!(ea.meta, eb.meta);
    assert_eq!(ea.observations, eb.observations);
    assert_eq!(ea.steps, eb.steps);
    assert_eq!(std::fs::read(&a[0]).unwrap(), std::fs::read(&b[0]).unwrap());
    assert_ne!(ea.observations, ec.observations);
}
