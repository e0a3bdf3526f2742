//! The replay invariant inside the trainer, and every target measured from the base policy's
//! own end point.
//!
//! A recorded chunk holds its logged ODE start x0 and the actions the robot received (rt-loop
//! decodes the policy's rows into poses, re-orthonormalising the 6D rotation, and records them
//! decoded). Before training, the trainer re-runs the base ODE from each chunk's x0 on its
//! recorded observations with its own trunk and head and no adapter:
//!
//! - **The check.** The end point, decoded the way rt-loop decodes it, must reproduce the
//!   logged row within [`REPLAY_TOLERANCE`]. A chunk that does not (a recording of another
//!   policy, observations joined from another run, a corrupt file) refuses its whole episode,
//!   named with the chunk and the deviation; the other episodes still train.
//! - **The targets.** The end point e (normalised) replaces the logged row as the reference:
//!   a sample's target becomes `e + (normalize(a_corr) − normalize(a_base))`. An anchor's
//!   target is then exactly the base ODE's end point (it asks for no edit), and a corrected
//!   row's target differs from it by exactly the nudge's edit in normalised space, without the
//!   rounding and re-orthonormalisation residual that lies between the raw end point and the
//!   decoded row.
//!
//! Chunks that ran with an adapter (`adapter_id` ≠ 0) are not re-run against the base: their
//! logged rows stay the reference, and they are counted.

use super::base::BasePolicy;
use super::flow_edit::{BatchGuide, EditSample, integrate};
use super::trunk::Trunk;
use crate::dataset::corrections::CorrectionSample;
use shm_types::action::Action;
use shm_types::dims::ACTION_DIM;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Largest deviation, in policy units (metres, 6D rotation entries, gripper), between a
/// replayed and a logged row that still counts as the same chunk. The trainer's head runs in
/// f64 over ONNX Runtime's f32 trunk, inference's merged head in f32: on the demo's recordings
/// the two agree within about 1e-6; another policy or misjoined observations differ by
/// centimetres.
pub const REPLAY_TOLERANCE: f32 = 1e-4;

/// What the replay found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayCheck {
    /// Chunks re-run against the base policy.
    pub checked: usize,
    /// Chunks that ran with an adapter (not re-run, their logged rows kept).
    pub adapted: usize,
    /// Largest deviation of a kept chunk's decoded end point from its logged row.
    pub worst: f32,
    /// Where that was (`episode chunk seq`).
    pub worst_at: String,
    /// Largest distance between a kept sample's old and new target (normalised): the residual
    /// the logged rows carried.
    pub largest_shift: f32,
    /// Refused episodes, each with the first chunk that failed.
    pub refused: Vec<Refusal>,
}

/// An episode refused by the replay check: its first chunk that the base policy does not
/// reproduce.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "{} chunk {chunk_seq}: the base policy re-run from its x0 is off by {} (tolerance \
     {tolerance:.0e}): recorded with another policy or joined with other observations",
    episode.display(),
    deviation.map_or("more than a valid action".into(), |d| format!("{d:.2e}"))
)]
pub struct Refusal {
    /// The episode file.
    pub episode: PathBuf,
    /// The chunk.
    pub chunk_seq: u64,
    /// Its largest deviation (`None`: the end point decodes to no valid action).
    pub deviation: Option<f32>,
    /// The tolerance it broke.
    pub tolerance: f32,
}

/// The base policy's end points of the samples `run` (each under its seam guide), batched.
fn base_end_points(
    trunk: &mut dyn Trunk,
    base: &BasePolicy,
    samples: &[EditSample],
    run: &[usize],
    ode_steps: usize,
) -> anyhow::Result<Vec<f32>> {
    let Some(&first) = run.first() else {
        return Ok(Vec::new());
    };
    let x0: Vec<f32> = run.iter().flat_map(|&i| samples[i].x0.clone()).collect();
    let cond: Vec<f32> = run.iter().flat_map(|&i| samples[i].cond.clone()).collect();
    let batch: Vec<&EditSample> = run.iter().map(|&i| &samples[i]).collect();
    let a = base.head.out();
    let guide = BatchGuide::of(&batch, samples[first].x0.len() / a, a);
    integrate(
        trunk,
        &base.head,
        None,
        &x0,
        &cond,
        run.len(),
        ode_steps,
        &guide,
    )
}

/// Re-runs the base ODE for every sample (`joined[i]` is the joined chunk of `samples[i]`),
/// checks it against the logged rows and moves every kept sample's target onto the end point
/// (see the module's documentation); the kept samples in their order and what was found.
pub fn rebase_on_end_points(
    trunk: &mut dyn Trunk,
    base: &BasePolicy,
    joined: &[&CorrectionSample],
    samples: Vec<EditSample>,
    tolerance: f32,
) -> anyhow::Result<(Vec<EditSample>, ReplayCheck)> {
    anyhow::ensure!(
        joined.len() == samples.len(),
        "{} joined chunks for {} samples",
        joined.len(),
        samples.len()
    );
    let ode_steps = base.package.manifest.ode_steps;
    let run: Vec<usize> = (0..samples.len())
        .filter(|&i| joined[i].adapter_id == 0)
        .collect();
    let mut check = ReplayCheck {
        adapted: samples.len() - run.len(),
        ..ReplayCheck::default()
    };
    let ends = base_end_points(trunk, base, &samples, &run, ode_steps)?;
    let per = ends.len() / run.len().max(1);
    let mut end_of: BTreeMap<usize, &[f32]> = BTreeMap::new();
    let mut refused: BTreeMap<PathBuf, Refusal> = BTreeMap::new();
    let mut deviation_of: BTreeMap<usize, f32> = BTreeMap::new();
    for (k, &i) in run.iter().enumerate() {
        let end = &ends[k * per..(k + 1) * per];
        let j = joined[i];
        let deviation = decoded_deviation(base, end, &j.a_base);
        check.checked += 1;
        if deviation.is_none_or(|d| d > tolerance) {
            refused.entry(j.episode.clone()).or_insert_with(|| Refusal {
                episode: j.episode.clone(),
                chunk_seq: j.chunk_seq,
                deviation,
                tolerance,
            });
        } else if let Some(d) = deviation {
            deviation_of.insert(i, d);
        }
        end_of.insert(i, end);
    }
    check.refused = refused.values().cloned().collect();
    let mut kept = Vec::with_capacity(samples.len());
    for (i, mut s) in samples.into_iter().enumerate() {
        let j = joined[i];
        if refused.contains_key(&j.episode) {
            continue;
        }
        if let Some(end) = end_of.get(&i) {
            let logged: Vec<f32> = j
                .a_base
                .iter()
                .flat_map(|a| base.actions.normalize(a))
                .collect();
            for ((t, e), l) in s.target.iter_mut().zip(end.iter()).zip(&logged) {
                let moved = e + (*t - l);
                check.largest_shift = check.largest_shift.max((moved - *t).abs());
                *t = moved;
            }
            if let Some(&d) = deviation_of.get(&i)
                && d >= check.worst
            {
                check.worst = d;
                check.worst_at = format!("{} chunk {}", j.episode.display(), j.chunk_seq);
            }
        }
        kept.push(s);
    }
    Ok((kept, check))
}

/// Largest difference between the end point `end` (normalised, H rows), decoded as rt-loop
/// decodes it, and the logged rows; `None` when a row is no valid action.
fn decoded_deviation(base: &BasePolicy, end: &[f32], logged: &[[f32; ACTION_DIM]]) -> Option<f32> {
    let mut worst = 0.0f32;
    for (row, l) in end.chunks(ACTION_DIM).zip(logged) {
        let raw: [f32; ACTION_DIM] = row.try_into().ok()?;
        let decoded = Action::from_policy(&base.actions.denormalize(&raw))?.to_policy();
        for (d, l) in decoded.iter().zip(l) {
            worst = worst.max((d - l).abs());
        }
    }
    Some(worst)
}
