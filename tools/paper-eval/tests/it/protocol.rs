use paper_eval::protocol::{
    ConditionKind, Settings, Variant, correction_seed, hard_cells, ood_candidates, selection_seed,
    wilson,
};
use paper_eval::train::trainer_args;
use std::path::Path;
use tabletop::task::{Placement, TaskKind, WORKSPACE_CENTRE, WORKSPACE_X, WORKSPACE_Y};

#[test]
fn the_hard_cells_are_the_three_lowest_with_ties_to_the_lower_index() {
    let s = [(0, 5), (1, 0), (2, 3), (3, 0), (4, 9), (5, 3)];
    assert_eq!(hard_cells(&s), vec![1, 3, 2]);
}

#[test]
fn selection_correction_and_evaluation_seeds_are_apart() {
    for seed in [0, 1, 4242] {
        assert_ne!(selection_seed(seed), seed);
        assert_ne!(correction_seed(seed, 0, 0), correction_seed(seed, 1, 0));
        assert_ne!(correction_seed(seed, 0, 0), correction_seed(seed, 0, 1));
    }
}

/// Distance of a point outside the workspace rectangle to its nearest edge, m (0 inside).
fn outside_by(p: &Placement) -> f64 {
    let dx = (p.xy.x - WORKSPACE_CENTRE[0]).abs() - WORKSPACE_X / 2.0;
    let dy = (p.xy.y - WORKSPACE_CENTRE[1]).abs() - WORKSPACE_Y / 2.0;
    dx.max(0.0).hypot(dy.max(0.0))
}

#[test]
fn ood_candidates_lie_three_to_five_cm_outside_except_pourings_short_cup() {
    for task in [
        TaskKind::PickPlace,
        TaskKind::CupUpright,
        TaskKind::Insertion,
    ] {
        let c = ood_candidates(7, task, 6);
        assert_eq!(c.len(), 6);
        for cand in &c {
            assert_eq!(cand.kind, ConditionKind::OodHard);
            assert!(!cand.short_cup);
            let d = outside_by(&cand.placement());
            assert!((0.03 - 1e-9..=0.05 + 1e-9).contains(&d), "{d}");
        }
        assert_eq!(
            c,
            ood_candidates(7, task, 6),
            "the same seed, the same candidates"
        );
    }
    let pour = ood_candidates(7, TaskKind::Pouring, 6);
    assert_eq!(pour.len(), 1);
    assert!(pour[0].short_cup && pour[0].placement().in_workspace());
    assert!(pour[0].geometry(TaskKind::Pouring).cup_height < 0.08);
}

#[test]
fn wilson_intervals_match_their_closed_form() {
    let (lo, hi) = wilson(0, 10);
    assert_eq!(lo, 0.0);
    assert!((hi - 0.2775).abs() < 1e-3, "{hi}");
    let (lo, hi) = wilson(5, 10);
    assert!(
        (lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3,
        "{lo} {hi}"
    );
    assert_eq!(wilson(0, 0), (0.0, 1.0));
}

#[test]
fn each_variant_trains_with_its_own_flags_and_the_same_seed() {
    let s = Settings::paper(1, 10, 500);
    let p = Path::new;
    let args = |v| trainer_args(v, &s, 9, p("eps"), p("base"), p("out"), 2);
    assert!(args(Variant::Base).is_none());
    let has = |v, flag: &str| args(v).unwrap().iter().any(|a| a == flag);
    assert_eq!(args(Variant::Fc).unwrap()[0], "correct");
    assert_eq!(args(Variant::Rt).unwrap()[0], "retrain");
    assert!(has(Variant::FcNoGate, "--no-gate") && !has(Variant::Fc, "--no-gate"));
    assert!(
        has(Variant::FcNoRollouts, "--no-anchors") && has(Variant::RtNoRollouts, "--no-anchors")
    );
    assert!(!has(Variant::Fc, "--no-anchors") && !has(Variant::Rt, "--no-anchors"));
    let rt = args(Variant::Rt).unwrap();
    let at = rt.iter().position(|a| a == "--epochs").unwrap();
    assert_eq!(rt[at + 1], "500");
    for v in Variant::ALL.into_iter().skip(1) {
        let a = args(v).unwrap();
        let at = a.iter().position(|x| x == "--seed").unwrap();
        assert_eq!(a[at + 1], "9", "{v:?}");
    }
}
