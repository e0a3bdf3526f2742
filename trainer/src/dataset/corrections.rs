//! Correction samples (paper §IV-C): rt-loop's per-step records joined with inference's
//! per-chunk records into `S_i = {observation history, a_base[H], a_corr[H], x0, mask}`, plus
//! anchor samples from uncorrected successful rollouts (`a_corr = a_base`, mask 0).
//!
//! Join: a step belongs to the chunk whose `seq` equals its `chunk_seq`, at row
//! `index_in_chunk`; its stamp must lie where that row was due (`start + (index − first) ·
//! 0.1 s`, within half a period). Rows past the last executed one were never run: their a_corr
//! is a_base with the last executed step's offset b applied (the correction in force when the
//! chunk was cut off), and their mask repeats that step's mask. Rows before the first executed
//! one (the past when the chunk arrived) likewise take the first executed step's offset. The
//! observation history is the K newest observations at or before the chunk's observation
//! stamp.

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
}

/// Which episodes to use.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    /// Only these tasks (all when empty).
    pub tasks: Vec<String>,
    /// Only episodes carrying every one of these labels.
    pub labels: Vec<String>,
    /// Only episodes whose file stem is one of these (all when empty).
    pub episodes: Vec<String>,
    /// At most this many anchor samples (taken evenly over the anchor episodes' chunks).
    pub max_anchors: Option<usize>,
}

impl Selection {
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

fn history(ep: &Episode, chunk: &ChunkRecord) -> Option<Vec<ObservationRecord>> {
    let stamp = if chunk.observation_stamp_ns > 0 {
        chunk.observation_stamp_ns
    } else {
        chunk.start_stamp_ns
    };
    let upto: Vec<&ObservationRecord> = ep
        .observations
        .iter()
        .filter(|o| o.stamp_ns <= stamp)
        .collect();
    (upto.len() >= K_OBS).then(|| {
        upto[upto.len() - K_OBS..]
            .iter()
            .map(|o| (*o).clone())
            .collect()
    })
}

fn offset_of(step: &StepRecord) -> Option<Offset> {
    let v = step.offset?;
    Some(Offset::from_vector(
        &nalgebra::Vector6::from_row_slice(&v),
        step.offset_gripper,
    ))
}

/// The correction sample of one chunk of an episode, or why there is none.
pub fn join_chunk(
    ep: &Episode,
    chunk: &ChunkRecord,
    anchor: bool,
) -> Result<CorrectionSample, String> {
    let tag = format!("{} chunk {}", ep.path.display(), chunk.seq);
    if chunk.x0.len() != H_PRED || chunk.a_base.len() != H_PRED {
        return Err(format!(
            "{tag}: x0/a_base have {}/{} rows, need {H_PRED}",
            chunk.x0.len(),
            chunk.a_base.len()
        ));
    }
    if chunk
        .x0
        .iter()
        .chain(&chunk.a_base)
        .flatten()
        .any(|v| !v.is_finite())
    {
        return Err(format!("{tag}: NaN or infinity in x0 or a_base"));
    }
    let observations = history(ep, chunk)
        .ok_or_else(|| format!("{tag}: fewer than {K_OBS} observations before it"))?;
    let mut rows: Vec<Option<&StepRecord>> = vec![None; H_PRED];
    let first_index = chunk.first_index as usize;
    for s in ep.steps.iter().filter(|s| s.chunk_seq == chunk.seq) {
        let i = s.index_in_chunk as usize;
        if i >= H_PRED || i < first_index {
            return Err(format!(
                "{tag}: step index {i} outside the executed rows {first_index}..{H_PRED}"
            ));
        }
        let due = chunk.start_stamp_ns + (i - first_index) as u64 * ACTION_PERIOD_NS;
        if s.stamp_ns.abs_diff(due) > ACTION_PERIOD_NS / 2 {
            return Err(format!(
                "{tag}: step {i} stamped {} ns, due at {due} ns",
                s.stamp_ns
            ));
        }
        rows[i] = Some(s);
    }
    let last = rows
        .iter()
        .rposition(Option::is_some)
        .ok_or_else(|| format!("{tag}: no executed step"))?;
    let first = rows
        .iter()
        .position(Option::is_some)
        .expect("an executed row exists");
    let mut a_corr = chunk.a_base.clone();
    let mut mask = vec![false; H_PRED];
    if !anchor {
        for ((row, m), a) in rows
            .iter()
            .zip(mask.iter_mut())
            .zip(a_corr.iter_mut())
            .take(last + 1)
        {
            if let Some(s) = row {
                *m = s.mask;
                if s.mask {
                    *a = s.a_corr.unwrap_or(s.executed);
                }
            }
        }
        let head = rows[first].expect("first executed row exists");
        let tail = rows[last].expect("last executed row exists");
        for (step, range) in [(head, 0..first), (tail, last + 1..H_PRED)] {
            if let (true, Some(b)) = (step.mask, offset_of(step)) {
                for i in range {
                    let a = Action::from_policy(&chunk.a_base[i])
                        .ok_or_else(|| format!("{tag}: row {i} is not a valid action"))?;
                    a_corr[i] = b.apply(&a).to_policy();
                    mask[i] = true;
                }
            }
        }
    }
    if a_corr.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format!("{tag}: NaN or infinity in a_corr"));
    }
    Ok(CorrectionSample {
        episode: ep.path.clone(),
        task: ep.meta.task.clone(),
        chunk_seq: chunk.seq,
        observations,
        x0: chunk.x0.clone(),
        a_base: chunk.a_base.clone(),
        a_corr,
        mask,
        anchor,
    })
}

/// Adds one episode's samples to `set`: the chunks of corrected rollouts (corrected or not),
/// every chunk of uncorrected successful rollouts as anchors; other episodes contribute nothing.
pub fn add_episode(set: &mut CorrectionSet, ep: &Episode) {
    let corrected = ep.steps.iter().any(|s| s.mask);
    let success = ep.meta.outcome == Some(Outcome::Success);
    let anchor = match ep.meta.kind {
        EpisodeKind::Demonstration => {
            return set
                .skipped
                .push(format!("{}: a demonstration", ep.path.display()));
        }
        _ if corrected => false,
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
            Err(why) => set.skipped.push(why),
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
            add_episode(&mut set, &ep);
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
