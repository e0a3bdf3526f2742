//! Demonstration episodes → training windows (K = 2, H = 14, padded at the edges),
//! farthest-point downsampling, and normalisation.

use shm_types::episode::{
    EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use trainer::dataset::demonstrations::{load_demonstrations, windows};
use trainer::dataset::downsample::farthest_point_sample;
use trainer::dataset::{Normalization, TrainingSet};

fn step(i: usize) -> StepRecord {
    let mut executed = [0.0f32; 10];
    executed[0] = i as f32;
    executed[9] = if i > 5 { 0.0 } else { 1.0 };
    StepRecord {
        stamp_ns: i as u64 * 100_000_000,
        executed,
        a_base: None,
        offset: None,
        offset_gripper: None,
        a_corr: None,
        mask: false,
        chunk_seq: 0,
        index_in_chunk: 0,
        measured: None,
        control: None,
    }
}

fn observation(i: usize) -> ObservationRecord {
    let mut proprio = [0.0f32; 10];
    proprio[1] = i as f32;
    let points = (0..50).map(|k| [k as f32 * 0.01, i as f32, 0.1]).collect();
    ObservationRecord {
        stamp_ns: i as u64 * 100_000_000,
        points,
        proprio,
    }
}

fn write_episode(dir: &std::path::Path, name: &str, kind: EpisodeKind, n: usize) {
    let meta = EpisodeMeta {
        task: "pick-place".into(),
        seed: 1,
        kind,
        outcome: None,
        policy_id: 0,
        adapter_id: 0,
        config_hash: String::new(),
        labels: vec![],
    };
    let mut w = EpisodeWriter::create(&dir.join(name), &meta).unwrap();
    for i in 0..n {
        w.observation(&observation(i)).unwrap();
        w.step(&step(i)).unwrap();
    }
    w.finish(Outcome::Success).unwrap();
}

#[test]
fn windows_follow_maniflow_cutting() {
    let tmp = tempfile::Builder::new()
        .prefix("flowcorrect-trainer-windows-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    write_episode(dir, "a.mcap", EpisodeKind::Demonstration, 20);
    write_episode(dir, "b.mcap", EpisodeKind::Rollout, 5);
    let eps = load_demonstrations(dir).unwrap();
    assert_eq!(eps.len(), 1, "rollouts are not demonstrations");
    let w = windows(&eps[0], 8);
    assert_eq!(w.len(), 20);
    // Window i: frames i−1, i (the first repeated), actions i−1 … i+12 (clamped to 0 … 19).
    for (i, s) in w.iter().enumerate() {
        assert_eq!(s.frames.len(), 2);
        assert_eq!(s.frames[0].proprio[1], i.saturating_sub(1) as f32);
        assert_eq!(s.frames[1].proprio[1], i as f32);
        assert_eq!(s.frames[1].points.len(), 8);
        assert_eq!(s.actions.len(), 14);
        for (h, a) in s.actions.iter().enumerate() {
            let want = (i as isize - 1 + h as isize).clamp(0, 19) as f32;
            assert_eq!(a[0], want, "window {i} action {h}");
        }
    }
    let norm = Normalization::fit(&w).unwrap();
    assert_eq!(norm.action.min[0], 0.0);
    assert_eq!(norm.action.max[0], 19.0);
    // Dimensions the episode keeps constant are widened, never scaled by thousands.
    let floor = shm_types::normalization::FIT_MIN_RANGE;
    for (min, max) in norm
        .action
        .min
        .iter()
        .zip(&norm.action.max)
        .chain(norm.proprio.min.iter().zip(&norm.proprio.max))
    {
        assert!(max - min >= floor - 1e-6, "range {min} … {max}");
    }
    let set = TrainingSet::from_samples(&w, &norm, 8).unwrap();
    assert_eq!(set.len(), 20);
    assert!(
        set.actions
            .iter()
            .chain(&set.points)
            .chain(&set.proprio)
            .all(|v| (-1.0..=1.0).contains(v))
    );
}

#[test]
fn empty_folder_is_a_clear_error() {
    let tmp = tempfile::Builder::new()
        .prefix("flowcorrect-trainer-empty-")
        .tempdir()
        .unwrap();
    let e = load_demonstrations(tmp.path()).unwrap_err().to_string();
    assert!(e.contains("no demonstration episodes"), "{e}");
}

#[test]
fn farthest_point_sampling_spreads_and_pads() {
    // A dense cluster plus four far corners: the corners must be among the first picks.
    let mut pts: Vec<[f32; 3]> = (0..500)
        .map(|i| [(i % 20) as f32 * 1e-3, (i / 20) as f32 * 1e-3, 0.0])
        .collect();
    let corners = [
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
        [1.0, -1.0, 0.0],
        [-1.0, -1.0, 0.0],
    ];
    pts.extend_from_slice(&corners);
    let s = farthest_point_sample(&pts, 6);
    assert_eq!(s.len(), 6);
    for c in corners {
        assert!(s[..5].contains(&c), "corner {c:?} missing from {s:?}");
    }
    assert!(s.iter().all(|p| pts.contains(p)));
    // Distinct picks.
    for i in 0..s.len() {
        for j in 0..i {
            assert_ne!(s[i], s[j]);
        }
    }
    // Fewer points than M: repeated cyclically; none: origin.
    assert_eq!(
        farthest_point_sample(&corners, 6),
        vec![
            corners[0], corners[1], corners[2], corners[3], corners[0], corners[1]
        ]
    );
    assert_eq!(farthest_point_sample(&[], 3), vec![[0.0; 3]; 3]);
}
