//! What the trainer trains on from a live run, checked against inference's own computation:
//! the trainer's loader re-runs the base ODE for every sample (its replay check) and measures
//! every target from that end point; here inference's ONNX session re-runs each chunk on its
//! own, and
//!
//! - an anchor's target is the base policy's end point (stage 1's end-point term at a zero
//!   adapter, the mean squared difference, is ≤ 1e-8): anchors ask for no edit;
//! - a corrected row's target differs from the base end point by exactly the nudge's offset
//!   in normalised space: `normalize(a_base ⊕ b) − normalize(a_base)` with `b` the offset
//!   rt-loop recorded at that step and `a_base` the row it decoded.

use shm_types::action::Action;
use shm_types::dims::ACTION_DIM;
use shm_types::episode::{Episode, StepRecord};
use shm_types::offset::Offset;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use trainer::dataset::corrections::{CorrectionSample, Selection, load_corrections};
use trainer::flowcorrect::base::BasePolicy;
use trainer::flowcorrect::command::edit_samples;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::flowcorrect::encoder::OrtConditioner;
use trainer::flowcorrect::rebase::{REPLAY_TOLERANCE, rebase_on_end_points};
use trainer::replay::Replayer;

/// Largest mean squared difference between an anchor's target and the base end point.
const ANCHOR_END_POINT: f64 = 1e-8;
/// Largest difference, normalised, between a corrected row's target edit and the nudge's.
const NUDGE_EDIT: f32 = 1e-4;

/// What the check found (printed by the test).
#[derive(Debug, Default)]
pub struct TargetCheck {
    pub anchors: usize,
    pub corrected_rows: usize,
    pub worst_anchor_mse: f64,
    pub worst_edit_error: f32,
    pub largest_edit: f32,
}

/// Checks the trainer's samples of `episodes` (the run's folder) for `policy`; panics with
/// `kept` (where the run is kept) on a violation.
pub fn check(episodes: &Path, policy: &Path, replayer: &mut Replayer, kept: &str) -> TargetCheck {
    let set = load_corrections(episodes, &Selection::default()).unwrap();
    let joined: Vec<CorrectionSample> = set
        .corrections
        .iter()
        .chain(&set.anchors)
        .filter(|s| s.adapter_id == 0)
        .cloned()
        .collect();
    assert!(
        joined.iter().any(|s| s.anchor) && joined.iter().any(|s| !s.anchor),
        "anchors and corrections {kept}"
    );
    let base = BasePolicy::load(policy).unwrap();
    let samples = {
        let mut conditioner = OrtConditioner::new(&base.package, 1).unwrap();
        edit_samples(&joined, &base, &mut conditioner).unwrap()
    };
    let cfg = FlowCorrectConfig::new(episodes, policy, episodes);
    let mut trunk = base
        .trunk(1, cfg.trunk_rows(&base.package.manifest.dims))
        .unwrap();
    let refs: Vec<&CorrectionSample> = joined.iter().collect();
    let (rebased, replay) =
        rebase_on_end_points(&mut trunk, &base, &refs, samples, REPLAY_TOLERANCE).unwrap();
    assert!(replay.refused.is_empty(), "{:?} {kept}", replay.refused);
    assert_eq!(rebased.len(), joined.len(), "{kept}");

    let mut files: BTreeMap<PathBuf, Episode> = BTreeMap::new();
    let mut out = TargetCheck::default();
    for (j, s) in joined.iter().zip(&rebased) {
        let ep = files
            .entry(j.episode.clone())
            .or_insert_with(|| Episode::read(&j.episode).unwrap());
        let chunk = ep.chunks.iter().find(|c| c.seq == j.chunk_seq).unwrap();
        let end: Vec<f32> = replayer
            .replay_chunk(ep, chunk)
            .unwrap_or_else(|e| panic!("{} chunk {}: {e} {kept}", j.episode.display(), j.chunk_seq))
            .x_final
            .iter()
            .flatten()
            .copied()
            .collect();
        if j.anchor {
            let mse = s
                .target
                .iter()
                .zip(&end)
                .map(|(t, e)| f64::from(t - e).powi(2))
                .sum::<f64>()
                / end.len() as f64;
            out.anchors += 1;
            out.worst_anchor_mse = out.worst_anchor_mse.max(mse);
            continue;
        }
        for step in ep
            .steps
            .iter()
            .filter(|st| st.chunk_seq == j.chunk_seq && st.mask)
        {
            let row = step.index_in_chunk as usize;
            let nudge = nudge_edit(&base, step, &j.a_base[row]);
            for (k, n) in nudge.iter().enumerate() {
                let i = row * ACTION_DIM + k;
                let edit = s.target[i] - end[i];
                out.worst_edit_error = out.worst_edit_error.max((edit - n).abs());
                out.largest_edit = out.largest_edit.max(n.abs());
            }
            out.corrected_rows += 1;
        }
    }
    assert!(
        out.worst_anchor_mse <= ANCHOR_END_POINT,
        "an anchor asks for an edit: {out:?} {kept}"
    );
    assert!(
        out.corrected_rows > 0 && out.largest_edit > 1e-3,
        "no corrected row with a nudge: {out:?} {kept}"
    );
    assert!(
        out.worst_edit_error <= NUDGE_EDIT,
        "a corrected row's target is not the base end point moved by the nudge: {out:?} {kept}"
    );
    out
}

/// `normalize(a ⊕ b) − normalize(a)` for the decoded row `a` and the offset `b` recorded at
/// `step`.
fn nudge_edit(
    base: &BasePolicy,
    step: &StepRecord,
    a_base: &[f32; ACTION_DIM],
) -> [f32; ACTION_DIM] {
    let v = step.offset.expect("a corrected step records its offset");
    let b = Offset::from_vector(&nalgebra::Vector6::from_row_slice(&v), step.offset_gripper);
    let a = Action::from_policy(a_base).expect("a valid action");
    let moved = base.actions.normalize(&b.apply(&a).to_policy());
    let at = base.actions.normalize(&a.to_policy());
    std::array::from_fn(|k| moved[k] - at[k])
}
