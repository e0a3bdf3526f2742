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

#[test]
fn a_steady_expert_repeats_one_style_and_varies_only_its_aim() {
    use rand::SeedableRng;
    use tabletop::expert::{Style, Variety};
    for kind in TaskKind::ALL {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (a, b) = (
            Style::draw_with(kind, Variety::Steady, &mut rng),
            Style::draw_with(kind, Variety::Steady, &mut rng),
        );
        let nominal = Style::nominal();
        for s in [a, b] {
            let only_aim = Style {
                grasp_error: nominal.grasp_error,
                place_error: nominal.place_error,
                ..s
            };
            assert_eq!(only_aim, nominal, "{}: {s:?}", kind.name());
            let limit = if kind == TaskKind::Insertion {
                0.0008
            } else {
                0.0015
            };
            assert!(s.grasp_error[0].abs() <= limit && s.grasp_error[1].abs() <= 2.0 * limit);
            assert!(s.place_error.iter().all(|e| e.abs() <= limit));
        }
        assert_ne!(a.grasp_error, b.grasp_error, "{}", kind.name());
        // A person's variety changes more than the aim.
        let person = Style::draw_with(kind, Variety::Person, &mut rng);
        assert_ne!(person.speed, nominal.speed);
    }
    for v in Variety::ALL {
        assert_eq!(Variety::from_name(v.name()), Some(v));
    }
    assert_eq!(Variety::from_name("calm"), None);
    for p in tabletop::expert::Pace::ALL {
        assert_eq!(tabletop::expert::Pace::from_name(p.name()), Some(p));
    }
    assert_eq!(tabletop::expert::Pace::from_name("fast"), None);
    // Every drawn style is at the free pace unless asked otherwise.
    assert_eq!(Style::nominal().pace, tabletop::expert::Pace::Free);
}

#[test]
fn steady_demonstrations_succeed_and_share_their_timing() {
    use sim_eval::sim_world::record_spread_demonstrations;
    use tabletop::expert::{Pace, Variety};
    use tabletop::task::Spread;
    let tmp = tempfile::tempdir().unwrap();
    let files = record_spread_demonstrations(
        TaskGeometry::paper(TaskKind::PickPlace),
        2,
        7,
        Spread::Lattice,
        Variety::Steady,
        Pace::Robot,
        &tmp.path().join("demos"),
    )
    .unwrap();
    assert_eq!(files.len(), 2);
    let lengths: Vec<usize> = files
        .iter()
        .map(|f| {
            let ep = Episode::read(f).unwrap();
            assert_eq!(ep.meta.outcome, Some(Outcome::Success));
            ep.steps.len()
        })
        .collect();
    // Same speed and pauses: the lengths differ only by the distances to the placements.
    assert!(
        lengths[0].abs_diff(lengths[1]) <= 10,
        "steady demonstrations of {lengths:?} steps"
    );
}
