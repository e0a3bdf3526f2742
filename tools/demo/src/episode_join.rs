//! One episode file per rollout, as the trainer and the report read it: rt-loop records the
//! executed steps and the chunks it accepted, inference records the observations each chunk
//! was conditioned on; the demo, which judges the outcome in the scene, joins the two into one
//! file with the final meta (kind, outcome, labels, ids).

use shm_types::episode::{Episode, EpisodeKind, EpisodeMeta, EpisodeWriter, Outcome};
use std::path::Path;

/// What the joined episode is about (the parts rt-loop and inference cannot know).
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeFacts {
    /// Task name.
    pub task: String,
    /// Scene seed.
    pub seed: u64,
    /// Outcome judged in the scene.
    pub outcome: Outcome,
    /// Labels (position, phase, …).
    pub labels: Vec<String>,
    /// Hash of the demo configuration.
    pub config_hash: String,
}

/// Joins rt-loop's episode (`steps`, `chunks`) and inference's (`observations`, `chunks`)
/// into `out`. Chunks come from rt-loop (the ones it executed) when it recorded any, else from
/// inference. Returns the joined episode as written.
pub fn join_episode(
    rt_loop: &Path,
    inference: Option<&Path>,
    facts: &EpisodeFacts,
    out: &Path,
) -> anyhow::Result<Episode> {
    let rt = Episode::read(rt_loop)?;
    let inf = match inference {
        Some(p) if p.exists() => Some(Episode::read(p)?),
        _ => None,
    };
    let chunks = if rt.chunks.is_empty() {
        inf.as_ref().map(|e| e.chunks.clone()).unwrap_or_default()
    } else {
        rt.chunks.clone()
    };
    let observations = inf.map(|e| e.observations).unwrap_or_default();
    let corrected = rt.steps.iter().any(|s| s.mask);
    let policy_id = chunks
        .iter()
        .map(|c| c.policy_id)
        .find(|&id| id != 0)
        .unwrap_or(0);
    let adapter_id = chunks
        .iter()
        .rev()
        .map(|c| c.adapter_id)
        .find(|&id| id != 0)
        .unwrap_or(0);
    let meta = EpisodeMeta {
        task: facts.task.clone(),
        seed: facts.seed,
        kind: if corrected {
            EpisodeKind::CorrectedRollout
        } else {
            EpisodeKind::Rollout
        },
        outcome: None,
        policy_id,
        adapter_id,
        config_hash: facts.config_hash.clone(),
        labels: facts.labels.clone(),
    };
    let mut w = EpisodeWriter::create(out, &meta)?;
    // Interleave by time so a reader (Foxglove) plays the file in order.
    let mut events: Vec<(u64, u8, usize)> = Vec::new();
    events.extend(
        observations
            .iter()
            .enumerate()
            .map(|(i, o)| (o.stamp_ns, 0, i)),
    );
    events.extend(
        chunks
            .iter()
            .enumerate()
            .map(|(i, c)| (c.start_stamp_ns, 1, i)),
    );
    events.extend(rt.steps.iter().enumerate().map(|(i, s)| (s.stamp_ns, 2, i)));
    events.sort();
    for (_, kind, i) in events {
        match kind {
            0 => w.observation(&observations[i])?,
            1 => w.chunk(&chunks[i])?,
            _ => w.step(&rt.steps[i])?,
        }
    }
    w.finish(facts.outcome)?;
    Ok(Episode::read(out)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::episode::{ChunkRecord, ObservationRecord, StepRecord};

    fn step(t: u64, mask: bool) -> StepRecord {
        StepRecord {
            stamp_ns: t,
            executed: [0.1; 10],
            a_base: Some([0.1; 10]),
            offset: Some([0.0; 6]),
            offset_gripper: None,
            a_corr: Some([0.1; 10]),
            mask,
            chunk_seq: 1,
            index_in_chunk: (t / 100) as u32,
            measured: None,
            control: None,
        }
    }

    fn chunk(adapter_id: u64) -> ChunkRecord {
        ChunkRecord {
            seq: 1,
            start_stamp_ns: 0,
            first_index: 0,
            observation_stamp_ns: 0,
            x0: vec![[0.0; 10]; 14],
            a_base: vec![[0.1; 10]; 14],
            gate_alpha: 0.9,
            gate_open: adapter_id != 0,
            policy_id: 7,
            adapter_id,
            guide: Vec::new(),
            guide_weights: Vec::new(),
        }
    }

    fn meta(kind: EpisodeKind) -> EpisodeMeta {
        EpisodeMeta {
            task: "pick-place".into(),
            seed: 0,
            kind,
            outcome: None,
            policy_id: 0,
            adapter_id: 0,
            config_hash: String::new(),
            labels: vec![],
        }
    }

    #[test]
    fn joins_steps_chunks_and_observations_with_the_judged_outcome() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let rt_path = dir.join("rollout-1.mcap");
        let inf_path = dir.join("inference-1.mcap");
        let mut rt = EpisodeWriter::create(&rt_path, &meta(EpisodeKind::Rollout)).unwrap();
        rt.chunk(&chunk(3)).unwrap();
        for t in [0, 100, 200] {
            rt.step(&step(t, t == 100)).unwrap();
        }
        rt.finish(Outcome::Aborted).unwrap();
        let mut inf = EpisodeWriter::create(&inf_path, &meta(EpisodeKind::Rollout)).unwrap();
        for t in [0, 50] {
            inf.observation(&ObservationRecord {
                stamp_ns: t,
                points: vec![[0.0, 0.1, 0.2]],
                proprio: [0.0; 10],
            })
            .unwrap();
        }
        drop(inf); // a writer that never finished: everything flushed is still read
        let facts = EpisodeFacts {
            task: "pick-place".into(),
            seed: 4,
            outcome: Outcome::Success,
            labels: vec!["position:hard".into()],
            config_hash: "abc".into(),
        };
        let out = dir.join("joined.mcap");
        let ep = join_episode(&rt_path, Some(&inf_path), &facts, &out).unwrap();
        assert_eq!(ep.meta.outcome, Some(Outcome::Success));
        assert_eq!(ep.meta.kind, EpisodeKind::CorrectedRollout);
        assert_eq!((ep.meta.policy_id, ep.meta.adapter_id), (7, 3));
        assert_eq!(ep.meta.labels, vec!["position:hard".to_owned()]);
        assert_eq!(
            (ep.steps.len(), ep.chunks.len(), ep.observations.len()),
            (3, 1, 2)
        );
        assert!(!ep.truncated);
    }
}
