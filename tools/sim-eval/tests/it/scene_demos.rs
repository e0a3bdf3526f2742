//! Demonstrations are recorded in the episode format at 10 Hz: point clouds, proprio and the
//! expert's executed actions.

use shm_types::action::Action;
use shm_types::dims::ACTION_PERIOD_NS;
use shm_types::episode::{Episode, EpisodeKind, Outcome};
use sim_eval::sim_world::record_demonstrations;
use tabletop::task::{TaskGeometry, TaskKind};

#[test]
fn demonstrations_are_readable_episodes_at_10_hz() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("demos");
    let files =
        record_demonstrations(TaskGeometry::paper(TaskKind::PickPlace), 2, 7, &dir).unwrap();
    assert_eq!(files.len(), 2);
    let mut durations = Vec::new();
    for f in &files {
        let ep = Episode::read(f).unwrap();
        assert_eq!(ep.meta.kind, EpisodeKind::Demonstration);
        assert_eq!(ep.meta.outcome, Some(Outcome::Success));
        assert_eq!(ep.meta.task, "pick-place");
        assert_eq!(ep.observations.len(), ep.steps.len());
        assert!(ep.observations.len() > 50);
        for w in ep.observations.windows(2) {
            let dt = w[1].stamp_ns - w[0].stamp_ns;
            assert!(
                dt.abs_diff(ACTION_PERIOD_NS) <= 8_000_000,
                "observation gap {dt}"
            );
        }
        for (o, s) in ep.observations.iter().zip(&ep.steps) {
            assert_eq!(o.stamp_ns, s.stamp_ns);
            assert!(!o.points.is_empty() && o.points.len() <= 4096);
            assert!(Action::from_policy(&s.executed).is_some());
            assert_eq!(s.measured, Some(o.proprio));
        }
        // The gripper closes and opens again during a pick and place.
        let g: Vec<f32> = ep.steps.iter().map(|s| s.executed[9]).collect();
        assert_eq!(g[0], 1.0);
        assert!(g.contains(&0.0));
        assert_eq!(*g.last().unwrap(), 1.0);
        durations.push(ep.observations.len());
    }
    assert_ne!(
        durations[0], durations[1],
        "two demonstrations with the same timing"
    );
}
