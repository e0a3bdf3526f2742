//! Joining rt-loop's step records with inference's chunk records into correction samples and
//! anchors, selection by task and label, and bad records left out with a reason.

use shm_types::action::Action;
use shm_types::dims::{ACTION_PERIOD_NS, H_EXEC, H_PRED};
use shm_types::episode::{
    ChunkRecord, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use shm_types::offset::Offset;
use shm_types::pose::Pose;
use trainer::dataset::corrections::{CorrectionSample, Selection, load_corrections};

const OFFSET: [f64; 6] = [0.01, -0.02, 0.0, 0.0, 0.0, 0.1];

fn action(k: usize) -> [f32; 10] {
    let pose = Pose::new(
        nalgebra::Vector3::new(0.4 + 0.01 * k as f64, 0.1, 0.3),
        nalgebra::UnitQuaternion::identity(),
    );
    Action::new(pose, 1.0).to_policy()
}

fn corrected(a: &[f32; 10]) -> [f32; 10] {
    let b = Offset::from_vector(&nalgebra::Vector6::from_row_slice(&OFFSET), None);
    b.apply(&Action::from_policy(a).unwrap()).to_policy()
}

/// An episode of `chunks` chunks, H_EXEC steps each; steps of chunk `c` row `i` are corrected
/// when `corrected_at(c, i)`.
fn write_episode(
    path: &std::path::Path,
    kind: EpisodeKind,
    outcome: Outcome,
    labels: &[&str],
    chunks: u64,
    corrected_at: impl Fn(u64, usize) -> bool,
) {
    write_episode_with(path, kind, outcome, labels, chunks, 0, |a| a, corrected_at)
}

/// As [`write_episode`], each chunk executed from row `first` (rows `first..first + H_EXEC`),
/// the chunk records' rows as `raw` makes them.
#[allow(clippy::too_many_arguments)]
fn write_episode_with(
    path: &std::path::Path,
    kind: EpisodeKind,
    outcome: Outcome,
    labels: &[&str],
    chunks: u64,
    first: usize,
    raw: impl Fn([f32; 10]) -> [f32; 10],
    corrected_at: impl Fn(u64, usize) -> bool,
) {
    let meta = EpisodeMeta {
        task: "pick-place".into(),
        seed: 1,
        kind,
        outcome: None,
        policy_id: 9,
        adapter_id: 0,
        config_hash: String::new(),
        labels: labels.iter().map(|s| s.to_string()).collect(),
    };
    let mut w = EpisodeWriter::create(path, &meta).unwrap();
    let t0 = 1_000_000_000u64;
    w.observation(&ObservationRecord {
        stamp_ns: t0 - 2 * ACTION_PERIOD_NS,
        points: vec![[0.0, 0.0, -1.0]],
        proprio: action(0),
    })
    .unwrap();
    for c in 0..chunks {
        let start = t0 + c * H_EXEC as u64 * ACTION_PERIOD_NS;
        w.observation(&ObservationRecord {
            stamp_ns: start - ACTION_PERIOD_NS,
            points: vec![[c as f32, 0.0, 0.0]],
            proprio: action(0),
        })
        .unwrap();
        let a_base: Vec<[f32; 10]> = (0..H_PRED)
            .map(|k| action(c as usize * H_EXEC + k))
            .collect();
        w.chunk(&ChunkRecord {
            seq: c,
            start_stamp_ns: start,
            first_index: first as u32,
            observation_stamp_ns: start - ACTION_PERIOD_NS,
            x0: vec![[0.1 * c as f32; 10]; H_PRED],
            a_base: a_base.iter().map(|a| raw(*a)).collect(),
            gate_alpha: 0.0,
            gate_open: false,
            policy_id: 9,
            adapter_id: 0,
            guide: Vec::new(),
            guide_weights: Vec::new(),
        })
        .unwrap();
        for (i, base) in a_base.iter().enumerate().skip(first).take(H_EXEC) {
            let mask = corrected_at(c, i);
            let a_corr = if mask { corrected(base) } else { *base };
            w.step(&StepRecord {
                stamp_ns: start + (i - first) as u64 * ACTION_PERIOD_NS + 1_000,
                executed: a_corr,
                a_base: Some(*base),
                offset: mask.then_some(OFFSET),
                offset_gripper: None,
                a_corr: Some(a_corr),
                mask,
                chunk_seq: c,
                index_in_chunk: i as u32,
                measured: None,
                control: None,
            })
            .unwrap();
        }
    }
    w.finish(outcome).unwrap();
}

/// A fresh folder for one test, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-corrections-{name}-"))
        .tempdir()
        .unwrap()
}

/// A corrected rollout (chunk 1 corrected from row 6 to the end of its executed part, chunk 0
/// not), a successful uncorrected rollout and a failed one.
fn write_join_episodes(d: &std::path::Path) {
    write_episode(
        &d.join("a-corrected.mcap"),
        EpisodeKind::CorrectedRollout,
        Outcome::Success,
        &["cell-2-3"],
        3,
        |c, i| c == 1 && i >= 6,
    );
    write_episode(
        &d.join("b-anchor.mcap"),
        EpisodeKind::Rollout,
        Outcome::Success,
        &["cell-0-0"],
        2,
        |_, _| false,
    );
    write_episode(
        &d.join("c-failed.mcap"),
        EpisodeKind::Rollout,
        Outcome::Failure,
        &["cell-2-3"],
        2,
        |_, _| false,
    );
}

/// Chunk 1 of the corrected rollout: its history, its mask from row 6, and a_corr = a_base
/// ⊕ b where corrected, including the rows past the executed ones.
fn check_corrected_chunk(s: &CorrectionSample) {
    assert_eq!(s.chunk_seq, 1);
    assert_eq!(s.x0, vec![[0.1; 10]; H_PRED]);
    assert_eq!(s.observations.len(), 2);
    assert_eq!(
        s.observations[1].points[0][0], 1.0,
        "the newest observation is the one before chunk 1"
    );
    for i in 0..H_PRED {
        assert_eq!(s.mask[i], i >= 6, "row {i}");
        let want = if i >= 6 {
            corrected(&s.a_base[i])
        } else {
            s.a_base[i]
        };
        for (k, w) in want.iter().enumerate() {
            assert!(
                (s.a_corr[i][k] - w).abs() < 1e-6,
                "row {i} dim {k}: {} vs {w}",
                s.a_corr[i][k]
            );
        }
    }
    // Rows past the executed ones carry the last correction (not a_base).
    assert!((s.a_corr[H_PRED - 1][0] - s.a_base[H_PRED - 1][0] - 0.01).abs() < 1e-6);
}

#[test]
fn joins_steps_and_chunks_into_samples_and_anchors() {
    let tmp = temp("join");
    let d = tmp.path();
    write_join_episodes(d);
    let set = load_corrections(d, &Selection::default()).unwrap();
    assert_eq!(set.corrections.len(), 1);
    assert_eq!(set.uncorrected.len(), 2);
    assert_eq!(set.anchors.len(), 2);
    assert!(
        set.skipped
            .iter()
            .any(|s| s.contains("c-failed") && s.contains("not successful")),
        "{:?}",
        set.skipped
    );
    check_corrected_chunk(&set.corrections[0]);
    for a in &set.anchors {
        assert!(a.anchor && a.mask.iter().all(|m| !m) && a.a_corr == a.a_base);
    }
}

#[test]
fn selections_filter_episodes_cap_anchors_and_keep_a_condition_free_of_them() {
    let tmp = temp("select");
    let d = tmp.path();
    write_join_episodes(d);
    let only = Selection {
        labels: vec!["cell-2-3".into()],
        ..Selection::default()
    };
    let set = load_corrections(d, &only).unwrap();
    assert_eq!((set.corrections.len(), set.anchors.len()), (1, 0));
    let capped = Selection {
        max_anchors: Some(1),
        ..Selection::default()
    };
    assert_eq!(load_corrections(d, &capped).unwrap().anchors.len(), 1);
    // The anchor's condition gives no anchors; the corrected rollout elsewhere still counts.
    let no_anchor_there = Selection {
        no_anchor_labels: vec!["cell-0-0".into()],
        ..Selection::default()
    };
    let set = load_corrections(d, &no_anchor_there).unwrap();
    assert_eq!((set.corrections.len(), set.anchors.len()), (1, 0));
    assert!(
        set.skipped
            .iter()
            .any(|s| s.contains("b-anchor") && s.contains("gives no anchors")),
        "{:?}",
        set.skipped
    );
    // At the corrected rollout's condition: its corrections are kept.
    let corrected_there = Selection {
        no_anchor_labels: vec!["cell-2-3".into()],
        ..Selection::default()
    };
    let set = load_corrections(d, &corrected_there).unwrap();
    assert_eq!((set.corrections.len(), set.anchors.len()), (1, 2));
    let other_task = Selection {
        tasks: vec!["pouring".into()],
        ..Selection::default()
    };
    assert_eq!(
        load_corrections(d, &other_task).unwrap(),
        Default::default()
    );
}

#[test]
fn rows_before_the_first_executed_one_take_its_correction() {
    let tmp = temp("first");
    let d = tmp.path();
    // Executed rows 2..12; chunk 0 corrected throughout, chunk 1 only from row 8.
    write_episode_with(
        &d.join("a.mcap"),
        EpisodeKind::CorrectedRollout,
        Outcome::Success,
        &[],
        2,
        2,
        |a| a,
        |c, i| c == 0 || i >= 8,
    );
    let set = load_corrections(d, &Selection::default()).unwrap();
    assert!(set.skipped.is_empty(), "{:?}", set.skipped);
    assert_eq!(set.corrections.len(), 2);
    let all = &set.corrections[0];
    assert_eq!(all.mask, vec![true; H_PRED]);
    for (base, corr) in all.a_base.iter().zip(&all.a_corr) {
        for (c, w) in corr.iter().zip(corrected(base)) {
            assert!((c - w).abs() < 1e-6);
        }
    }
    let late = &set.corrections[1];
    let expect: Vec<bool> = (0..H_PRED).map(|i| i >= 8).collect();
    assert_eq!(late.mask, expect);
    assert_eq!(late.a_corr[..8], late.a_base[..8]);
}

#[test]
fn a_corrected_rows_target_is_the_base_end_point_moved_by_the_nudge_alone() {
    // The policy's rows as it wrote them: the 6D rotation's first column 2 % long, as an
    // un-normalised network output is. rt-loop decodes (re-orthonormalises) before applying
    // b, and records the decoded row as the step's a_base.
    let raw = |a: [f32; 10]| {
        let mut r = a;
        for v in &mut r[3..6] {
            *v *= 1.02;
        }
        r
    };
    let tmp = temp("exact");
    let d = tmp.path();
    // Three chunks: chunk 2 corrected from row 4 to the episode's end.
    write_episode_raw(&d.join("a.mcap"), 3, raw, |c, i| c == 2 && i >= 4);
    let set = load_corrections(d, &Selection::default()).unwrap();
    assert!(set.skipped.is_empty(), "{:?}", set.skipped);
    let s = set.corrections.iter().find(|s| s.chunk_seq == 2).unwrap();
    for i in 0..H_PRED {
        let decoded = Action::from_policy(&s.a_base[i]).unwrap().to_policy();
        assert!(
            (decoded[3] - s.a_base[i][3] / 1.02).abs() < 1e-6,
            "the fixture's residual"
        );
        let nudge: Vec<f32> = corrected(&decoded)
            .iter()
            .zip(&decoded)
            .map(|(c, d)| c - d)
            .collect();
        let edit: Vec<f32> = s.a_corr[i]
            .iter()
            .zip(&s.a_base[i])
            .map(|(c, b)| c - b)
            .collect();
        // Executed rows 4..10, and rows 10.. past them with the last step's offset.
        let masked = i >= 4;
        assert_eq!(s.mask[i], masked, "row {i}");
        for k in 0..10 {
            let want = if masked { nudge[k] } else { 0.0 };
            assert!(
                (edit[k] - want).abs() < 1e-6,
                "row {i} dim {k}: edit {} vs nudge {want}",
                edit[k]
            );
        }
    }
    // The rotation's residual (2 % of the first column) is not part of any edit.
    assert!(s.a_corr[5][3] > 1.01);
}

/// [`write_episode_with`] from row 0, each chunk's rows recorded as `raw` makes them (the
/// steps record the decoded rows, as rt-loop does).
fn write_episode_raw(
    path: &std::path::Path,
    chunks: u64,
    raw: impl Fn([f32; 10]) -> [f32; 10],
    corrected_at: impl Fn(u64, usize) -> bool,
) {
    write_episode_with(
        path,
        EpisodeKind::CorrectedRollout,
        Outcome::Success,
        &[],
        chunks,
        0,
        raw,
        corrected_at,
    )
}

/// A failed corrected rollout of one chunk (row 2 corrected) written to `path`, read back.
fn failed_corrected_episode(path: &std::path::Path) -> shm_types::episode::Episode {
    write_episode(
        path,
        EpisodeKind::CorrectedRollout,
        Outcome::Failure,
        &[],
        1,
        |_, i| i == 2,
    );
    shm_types::episode::Episode::read(path).unwrap()
}

/// Writes `ep` to `path` again (after a test changed it), as a failed rollout.
fn rewrite(path: &std::path::Path, ep: &shm_types::episode::Episode) {
    let mut w = EpisodeWriter::create(path, &ep.meta).unwrap();
    for o in &ep.observations {
        w.observation(o).unwrap();
    }
    for c in &ep.chunks {
        w.chunk(c).unwrap();
    }
    for s in &ep.steps {
        w.step(s).unwrap();
    }
    w.finish(Outcome::Failure).unwrap();
}

/// Loads `d`'s corrections, asserts that none was taken and that a skipped one names
/// `reason`; returns the set.
fn nothing_but_skipped(
    d: &std::path::Path,
    reason: &str,
) -> trainer::dataset::corrections::CorrectionSet {
    let set = load_corrections(d, &Selection::default()).unwrap();
    assert!(set.corrections.is_empty());
    assert!(
        set.skipped.iter().any(|s| s.contains(reason)),
        "{:?}",
        set.skipped
    );
    set
}

#[test]
fn misstamped_steps_and_corrupt_files_are_reported() {
    let tmp = temp("bad");
    let d = tmp.path();
    let path = d.join("late.mcap");
    // Rewrite with a step stamped a full period late.
    let mut ep = failed_corrected_episode(&path);
    ep.steps[2].stamp_ns += ACTION_PERIOD_NS;
    rewrite(&path, &ep);
    let set = nothing_but_skipped(d, "step 2 stamped");

    // A corrupt file costs that file, not the folder: it is listed with its reason and the
    // readable episodes still load.
    std::fs::write(d.join("corrupt.mcap"), b"not an episode").unwrap();
    let with_corrupt = load_corrections(d, &Selection::default()).unwrap();
    assert!(
        with_corrupt
            .skipped
            .iter()
            .any(|s| s.contains("corrupt.mcap") && s.contains("unreadable")),
        "{:?}",
        with_corrupt.skipped
    );
    assert_eq!(with_corrupt.uncorrected.len(), set.uncorrected.len());
}

#[test]
fn a_chunk_whose_seam_guide_is_malformed_is_skipped_with_the_reason() {
    use trainer::dataset::corrections::chunk_guide;
    let tmp = temp("guide");
    let d = tmp.path();
    let path = d.join("guided.mcap");
    let mut ep = failed_corrected_episode(&path);
    assert_eq!(chunk_guide(&ep.chunks[0]), Ok(None), "sampled freely");
    let mut weights = vec![0.0; H_PRED];
    weights[0] = 1.0;
    ep.chunks[0].guide = vec![[0.5; 10]; H_PRED];
    ep.chunks[0].guide_weights = weights;
    let g = chunk_guide(&ep.chunks[0]).unwrap().unwrap();
    assert_eq!((g.weights[0], g.rows[0][3]), (1.0, 0.5));
    // Bad shapes and weights out of range are refused; the join names the guide.
    let mut bad = ep.chunks[0].clone();
    bad.guide_weights[2] = 1.5;
    assert!(chunk_guide(&bad).is_err());
    bad.guide_weights.truncate(3);
    assert!(chunk_guide(&bad).is_err());
    ep.chunks[0] = bad;
    rewrite(&path, &ep);
    nothing_but_skipped(d, "seam guide has 14 rows and 3 weights");
}
