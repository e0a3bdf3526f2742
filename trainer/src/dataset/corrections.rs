//! Correction samples (paper §IV-C): rt-loop's per-step records joined with inference's
//! per-chunk records into `S_i = {observation history, a_base[H], a_corr[H], x0, mask}`, plus
//! anchor samples from uncorrected successful rollouts (`a_corr = a_base`, mask 0).
//!
//! Join: a step belongs to the chunk whose `seq` equals its `chunk_seq`, at row
//! `index_in_chunk`; its stamp must lie where that row was due (`start + (index − first) ·
//! 0.1 s`, within half a period). A corrected row's target is the chunk's row moved by the
//! correction's edit alone (`a_base + (a_base ⊕ b − decoded a_base)`, see [`moved`]). Rows past
//! the last executed one were never run: their a_corr is a_base moved by the last executed
//! step's offset b (the correction in force when the chunk was cut off), and their mask
//! repeats that step's mask. Rows before the first executed one (the past when the chunk
//! arrived) likewise take the first executed step's offset. The observation history is the K
//! newest observations at or before the chunk's observation stamp.

use policy::seam_guide::SeamGuide;
use shm_types::action::Action;
use shm_types::dims::{ACTION_PERIOD_NS, H_PRED, K_OBS};
use shm_types::episode::{
    ChunkRecord, Episode, EpisodeKind, ObservationRecord, Outcome, StepRecord, Vec10, list_episodes,
};
use shm_types::offset::Offset;
use std::path::{Path, PathBuf};

/// One training sample: a chunk with what the robot was asked to do instead.
#[derive(Clone, Debug, PartialEq)]
pub struct CorrectionSample {
    /// Episode file it came from.
    pub episode: PathBuf,
    /// Task of the episode.
    pub task: String,
    /// Chunk sequence number.
    pub chunk_seq: u64,
    /// The adapter the chunk ran with (0: the base policy alone).
    pub adapter_id: u64,
    /// The K observation frames the chunk was conditioned on, oldest first.
    pub observations: Vec<ObservationRecord>,
    /// Logged ODE start, normalised policy space, H rows.
    pub x0: Vec<Vec10>,
    /// Base policy actions, H rows (policy space, not normalised).
    pub a_base: Vec<Vec10>,
    /// Corrected actions a_base ⊕ b, H rows (equal to a_base for anchors).
    pub a_corr: Vec<Vec10>,
    /// Per-row correction mask.
    pub mask: Vec<bool>,
    /// Whether this sample is an anchor (uncorrected successful rollout).
    pub anchor: bool,
    /// The seam guide the chunk was sampled under (normalised, H rows; empty: none).
    pub guide: Vec<Vec10>,
    /// The guide's weight per row (empty: none).
    pub guide_weights: Vec<f32>,
}

/// Which episodes to use (the `[selection]` section of `trainer correct`'s configuration).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Selection {
    /// Only these tasks (all when empty).
    pub tasks: Vec<String>,
    /// Only episodes carrying every one of these labels.
    pub labels: Vec<String>,
    /// Only episodes whose file stem is one of these (all when empty).
    pub episodes: Vec<String>,
    /// At most this many anchor samples (taken evenly over the anchor episodes' chunks).
    pub max_anchors: Option<usize>,
    /// Episodes carrying any of these labels give no anchors; their corrected rollouts still
    /// count. For the condition being corrected: a base policy's lucky success there, as an
    /// anchor, asks the adapter to keep the very behaviour the corrections change (the main
    /// job passes its hard position's label).
    pub no_anchor_labels: Vec<String>,
}

impl Selection {
    /// Whether `ep` may give anchors.
    fn anchors_allowed(&self, ep: &Episode) -> bool {
        !self
            .no_anchor_labels
            .iter()
            .any(|l| ep.meta.labels.contains(l))
    }

    fn accepts(&self, path: &Path, ep: &Episode) -> bool {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        (self.tasks.is_empty() || self.tasks.contains(&ep.meta.task))
            && self.labels.iter().all(|l| ep.meta.labels.contains(l))
            && (self.episodes.is_empty() || self.episodes.contains(&stem))
    }
}

/// The samples of a data folder.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CorrectionSet {
    /// Chunks with at least one corrected row.
    pub corrections: Vec<CorrectionSample>,
    /// Chunks from uncorrected successful rollouts.
    pub anchors: Vec<CorrectionSample>,
    /// Chunks of corrected rollouts where no row was corrected (gate negatives: the paper's
    /// y is 0 for every window of a rollout without a corrected step).
    pub uncorrected: Vec<CorrectionSample>,
    /// Chunks or episodes left out, with the reason.
    pub skipped: Vec<String>,
}

/// The observation history the chunk was conditioned on, oldest first, by inference's frame
/// rule: frame K−1 is the newest observation at or before the chunk's observation stamp, frame
/// k the one nearest `stamp(K−1) − (K−1−k) · 0.1 s` among those, so at the start of an episode
/// the first frame repeats. A stamp of 0 is the stamp of a frame taken at 0 (the simulated
/// clock starts there) when the episode has one, else missing (then the chunk's start).
pub fn history(ep: &Episode, chunk: &ChunkRecord) -> Option<Vec<ObservationRecord>> {
    let stamp = if chunk.observation_stamp_ns > 0 || ep.observations.iter().any(|o| o.stamp_ns == 0)
    {
        chunk.observation_stamp_ns
    } else {
        chunk.start_stamp_ns
    };
    let upto: Vec<&ObservationRecord> = ep
        .observations
        .iter()
        .filter(|o| o.stamp_ns <= stamp)
        .collect();
    let newest = i128::from(upto.last()?.stamp_ns);
    (0..K_OBS)
        .map(|k| {
            let want = newest - (K_OBS - 1 - k) as i128 * i128::from(ACTION_PERIOD_NS);
            upto.iter()
                .min_by_key(|o| (i128::from(o.stamp_ns) - want).abs())
                .map(|o| (*o).clone())
        })
        .collect()
}

fn offset_of(step: &StepRecord) -> Option<Offset> {
    let v = step.offset?;
    Some(Offset::from_vector(
        &nalgebra::Vector6::from_row_slice(&v),
        step.offset_gripper,
    ))
}

/// Why one chunk of an episode gives no correction sample: the episode file and the chunk,
/// and what is wrong ([`JoinFailure`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{episode} chunk {seq}: {failure}")]
pub struct JoinError {
    /// The episode file.
    pub episode: PathBuf,
    /// The chunk's sequence number.
    pub seq: u64,
    /// What is wrong with the chunk.
    pub failure: JoinFailure,
}

/// What is wrong with a chunk that cannot be joined (see [`JoinError`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum JoinFailure {
    /// The chunk's x0 or a_base does not hold H rows.
    #[error("x0/a_base have {x0_rows}/{a_base_rows} rows, need {}", H_PRED)]
    Rows {
        /// Rows of x0.
        x0_rows: usize,
        /// Rows of a_base.
        a_base_rows: usize,
    },
    /// The chunk's x0 or a_base holds NaN or infinity.
    #[error("NaN or infinity in x0 or a_base")]
    NonFiniteChunk,
    /// Fewer than K observations lie at or before the chunk's observation stamp.
    #[error("fewer than {} observations before it", K_OBS)]
    History,
    /// A step of the chunk names a row outside the rows that were executed.
    #[error(
        "step index {index} outside the executed rows {first_index}..{}",
        H_PRED
    )]
    StepIndex {
        /// The step's `index_in_chunk`.
        index: usize,
        /// The chunk's first executed row.
        first_index: usize,
    },
    /// A step is stamped more than half a period away from when its row was due.
    #[error("step {index} stamped {stamp_ns} ns, due at {due_ns} ns")]
    StepStamp {
        /// The step's `index_in_chunk`.
        index: usize,
        /// The step's stamp.
        stamp_ns: u64,
        /// When its row was due.
        due_ns: u64,
    },
    /// No step of the episode executed a row of the chunk.
    #[error("no executed step")]
    NoExecutedStep,
    /// A row of a_base is not a valid action, so the correction cannot be applied to it.
    #[error("row {row} is not a valid action")]
    InvalidAction {
        /// The row.
        row: usize,
    },
    /// The corrected actions hold NaN or infinity.
    #[error("NaN or infinity in a_corr")]
    NonFiniteCorrection,
    /// The chunk's seam guide does not hold H rows and H weights in [0, 1], every pinned row
    /// finite.
    #[error(
        "its seam guide has {rows} rows and {weights} weights (need {} each, weights in [0, 1], pinned rows finite)",
        H_PRED
    )]
    Guide {
        /// Rows of the guide.
        rows: usize,
        /// Weights of the guide.
        weights: usize,
    },
}

/// The correction sample of one chunk of an episode, or why there is none.
pub fn join_chunk(
    ep: &Episode,
    chunk: &ChunkRecord,
    anchor: bool,
) -> Result<CorrectionSample, JoinError> {
    let fail = |failure| JoinError {
        episode: ep.path.clone(),
        seq: chunk.seq,
        failure,
    };
    check_chunk(chunk).map_err(fail)?;
    let observations = history(ep, chunk).ok_or_else(|| fail(JoinFailure::History))?;
    let rows = executed_rows(ep, chunk).map_err(fail)?;
    let (a_corr, mask) = if anchor {
        (chunk.a_base.clone(), vec![false; H_PRED])
    } else {
        corrected_rows(chunk, &rows).map_err(fail)?
    };
    if a_corr.iter().flatten().any(|v| !v.is_finite()) {
        return Err(fail(JoinFailure::NonFiniteCorrection));
    }
    Ok(CorrectionSample {
        episode: ep.path.clone(),
        task: ep.meta.task.clone(),
        chunk_seq: chunk.seq,
        adapter_id: chunk.adapter_id,
        observations,
        x0: chunk.x0.clone(),
        a_base: chunk.a_base.clone(),
        a_corr,
        mask,
        anchor,
        guide: chunk.guide.clone(),
        guide_weights: chunk.guide_weights.clone(),
    })
}

/// The seam guide a chunk record was sampled under (`None`: sampled freely), or why it cannot
/// be one.
pub fn chunk_guide(c: &ChunkRecord) -> Result<Option<SeamGuide>, String> {
    if c.guide_weights.is_empty() && c.guide.is_empty() {
        return Ok(None);
    }
    if c.guide.len() != H_PRED || c.guide_weights.len() != H_PRED {
        return Err(format!(
            "seam guide of {} rows and {} weights",
            c.guide.len(),
            c.guide_weights.len()
        ));
    }
    let mut g = SeamGuide::NONE;
    for (dst, src) in g.rows.iter_mut().zip(&c.guide) {
        *dst = *src;
    }
    g.weights.copy_from_slice(&c.guide_weights);
    g.check()?;
    Ok(Some(g))
}

/// Checks that the chunk holds H finite rows of x0 and a_base.
fn check_chunk(chunk: &ChunkRecord) -> Result<(), JoinFailure> {
    if chunk.x0.len() != H_PRED || chunk.a_base.len() != H_PRED {
        return Err(JoinFailure::Rows {
            x0_rows: chunk.x0.len(),
            a_base_rows: chunk.a_base.len(),
        });
    }
    if chunk
        .x0
        .iter()
        .chain(&chunk.a_base)
        .flatten()
        .any(|v| !v.is_finite())
    {
        return Err(JoinFailure::NonFiniteChunk);
    }
    if chunk_guide(chunk).is_err() {
        return Err(JoinFailure::Guide {
            rows: chunk.guide.len(),
            weights: chunk.guide_weights.len(),
        });
    }
    Ok(())
}

/// The step that executed each of the chunk's H rows (none for rows never run), each checked
/// to lie in the executed rows and to be stamped when its row was due; at least one row ran.
fn executed_rows<'a>(
    ep: &'a Episode,
    chunk: &ChunkRecord,
) -> Result<Vec<Option<&'a StepRecord>>, JoinFailure> {
    let mut rows: Vec<Option<&StepRecord>> = vec![None; H_PRED];
    let first_index = chunk.first_index as usize;
    for s in ep.steps.iter().filter(|s| s.chunk_seq == chunk.seq) {
        let index = s.index_in_chunk as usize;
        if index >= H_PRED || index < first_index {
            return Err(JoinFailure::StepIndex { index, first_index });
        }
        let due_ns = chunk.start_stamp_ns + (index - first_index) as u64 * ACTION_PERIOD_NS;
        if s.stamp_ns.abs_diff(due_ns) > ACTION_PERIOD_NS / 2 {
            return Err(JoinFailure::StepStamp {
                index,
                stamp_ns: s.stamp_ns,
                due_ns,
            });
        }
        rows[index] = Some(s);
    }
    if rows.iter().all(Option::is_none) {
        return Err(JoinFailure::NoExecutedStep);
    }
    Ok(rows)
}

/// A corrected row's target: the chunk's own row (the ODE's end point, as the policy wrote it)
/// moved by exactly the correction's edit, `a_base + (a_base ⊕ b − from_policy(a_base))` in
/// policy space. rt-loop applies `b` to the action it decoded, whose 6D rotation it
/// re-orthonormalised; subtracting the decoded action removes that residual, so the edit the
/// adapter learns is the nudge alone. Normalisation is affine per dimension, so the target
/// differs from the base end point by the nudge's offset in normalised space as well. (The
/// demo's joined episodes carry rt-loop's chunk records, already decoded: there the residual
/// is zero and this is the recorded a_corr; with inference's raw rows it is not.)
fn moved(base: &Vec10, corrected: &Vec10, decoded: &Vec10) -> Vec10 {
    std::array::from_fn(|i| base[i] + (corrected[i] - decoded[i]))
}

/// a_corr and the mask of a corrected rollout's chunk. A row this chunk executed takes its
/// step's edit where that step was corrected; rows before the first and after the last
/// executed one take that step's offset when it was corrected (the correction in force when
/// the chunk began or was cut off).
///
/// Taking instead the mask and offset of whatever step of the episode was due at an
/// unexecuted row's time was measured and refused: on the simulated-clock correction-rate
/// test's fixed seeds the adapter fixed 3/10 (4/10 when only a release ended the carry-over)
/// instead of 7/10 of the hard cell. A correction carried over the whole horizon is what the
/// person meant for that chunk.
fn corrected_rows(
    chunk: &ChunkRecord,
    rows: &[Option<&StepRecord>],
) -> Result<(Vec<Vec10>, Vec<bool>), JoinFailure> {
    let executed = || rows.iter().flatten();
    let (Some(head), Some(tail)) = (executed().next(), executed().last()) else {
        return Err(JoinFailure::NoExecutedStep);
    };
    let first = rows.iter().position(Option::is_some).unwrap_or(0);
    let last = rows.iter().rposition(Option::is_some).unwrap_or(0);
    let decode = |row: usize| {
        Action::from_policy(&chunk.a_base[row]).ok_or(JoinFailure::InvalidAction { row })
    };
    let mut a_corr = chunk.a_base.clone();
    let mut mask = vec![false; H_PRED];
    for (row, executed) in rows.iter().enumerate() {
        let base = &chunk.a_base[row];
        let step = match executed {
            Some(s) => {
                mask[row] = s.mask;
                if s.mask {
                    let decoded = match s.a_base {
                        Some(d) => d,
                        None => decode(row)?.to_policy(),
                    };
                    a_corr[row] = moved(base, &s.a_corr.unwrap_or(s.executed), &decoded);
                }
                continue;
            }
            None if row < first => head,
            None if row > last => tail,
            None => continue,
        };
        if let (true, Some(b)) = (step.mask, offset_of(step)) {
            let a = decode(row)?;
            a_corr[row] = moved(base, &b.apply(&a).to_policy(), &a.to_policy());
            mask[row] = true;
        }
    }
    Ok((a_corr, mask))
}

/// Adds one episode's samples to `set`: the chunks of corrected rollouts (corrected or not),
/// every chunk of uncorrected successful rollouts as anchors (unless `anchors_allowed` is
/// false); other episodes contribute nothing.
pub fn add_episode(set: &mut CorrectionSet, ep: &Episode, anchors_allowed: bool) {
    let corrected = ep.steps.iter().any(|s| s.mask);
    let success = ep.meta.outcome == Some(Outcome::Success);
    let anchor = match ep.meta.kind {
        EpisodeKind::Demonstration => {
            return set
                .skipped
                .push(format!("{}: a demonstration", ep.path.display()));
        }
        _ if corrected => false,
        _ if success && !anchors_allowed => {
            return set.skipped.push(format!(
                "{}: uncorrected, at a condition that gives no anchors",
                ep.path.display()
            ));
        }
        _ if success => true,
        _ => {
            return set.skipped.push(format!(
                "{}: uncorrected and not successful",
                ep.path.display()
            ));
        }
    };
    for chunk in &ep.chunks {
        match join_chunk(ep, chunk, anchor) {
            Ok(s) if anchor => set.anchors.push(s),
            Ok(s) if s.mask.iter().any(|m| *m) => set.corrections.push(s),
            Ok(s) => set.uncorrected.push(s),
            Err(why) => set.skipped.push(why.to_string()),
        }
    }
}

/// Reads every selected episode in `dir` into a correction set. An unreadable episode file and
/// a chunk that cannot be joined are listed in `skipped` with the reason (the trainer prints
/// them): one bad file does not cost the folder. A folder that cannot be listed is an error.
pub fn load_corrections(dir: &Path, selection: &Selection) -> anyhow::Result<CorrectionSet> {
    let mut set = CorrectionSet::default();
    for path in list_episodes(dir)? {
        // One unreadable file (cut short by a crash, written by another tool) costs that
        // file, not the folder: it is skipped with its reason.
        let ep = match Episode::read(&path) {
            Ok(ep) => ep,
            Err(e) => {
                set.skipped
                    .push(format!("{}: unreadable: {e}", path.display()));
                continue;
            }
        };
        if selection.accepts(&path, &ep) {
            add_episode(&mut set, &ep, selection.anchors_allowed(&ep));
        }
    }
    if let Some(max) = selection.max_anchors
        && set.anchors.len() > max
    {
        let n = set.anchors.len();
        let keep: Vec<CorrectionSample> =
            (0..max).map(|k| set.anchors[k * n / max].clone()).collect();
        set.anchors = keep;
    }
    Ok(set)
}
