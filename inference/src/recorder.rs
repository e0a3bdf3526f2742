//! Recording what the trainer needs per chunk (observation history, x0, a_base, α, ids) in the
//! episode format, on a thread of its own.
//!
//! The serving thread fills a preallocated slot and hands it over through a bounded channel;
//! the recorder thread writes `/observation` records (each frame once) and a `/chunk` record
//! into `<folder>/inference-<episode>.mcap`, flushes, and returns the slot. With no free slot
//! the record is dropped and counted, never waited for. Chunks of episode 0 (none running)
//! are not recorded.

use policy::runner::ChunkMatrix;
use policy::seam_guide::SeamGuide;
use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::{K_OBS, PROPRIO_DIM};
use shm_types::episode::{ChunkRecord, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// Slots in flight between the serving and the recorder thread.
pub const SLOTS: usize = 8;

/// One chunk's record, fixed size.
pub struct ChunkSlot {
    /// Episode of the request.
    pub episode: u64,
    /// Request sequence.
    pub seq: u64,
    /// Start stamp of the chunk, ns.
    pub start_stamp_ns: u64,
    /// The row executed first.
    pub first_index: u32,
    /// Stamp of the newest observation frame, ns.
    pub observation_stamp_ns: u64,
    /// x0, normalised.
    pub x0: ChunkMatrix,
    /// The seam guide the chunk was sampled under.
    pub guide: SeamGuide,
    /// The policy's actions, policy space.
    pub a_base: ChunkMatrix,
    /// Gate α.
    pub gate_alpha: f32,
    /// Whether the adapter's head ran.
    pub gate_open: bool,
    /// Policy id.
    pub policy_id: u64,
    /// Adapter id (0 when none).
    pub adapter_id: u64,
    /// The full clouds of the frames, oldest first.
    pub frames: [Box<PointCloud>; K_OBS],
    /// Proprio of each frame.
    pub proprio: [[f32; PROPRIO_DIM]; K_OBS],
}

impl ChunkSlot {
    fn new() -> Box<Self> {
        Box::new(Self {
            episode: 0,
            seq: 0,
            start_stamp_ns: 0,
            first_index: 0,
            observation_stamp_ns: 0,
            x0: Default::default(),
            guide: SeamGuide::NONE,
            a_base: Default::default(),
            gate_alpha: 0.0,
            gate_open: false,
            policy_id: 0,
            adapter_id: 0,
            frames: std::array::from_fn(|_| Box::new(PointCloud::default())),
            proprio: [[0.0; PROPRIO_DIM]; K_OBS],
        })
    }
}

/// The serving thread's end.
pub struct Recorder {
    filled: Option<SyncSender<Box<ChunkSlot>>>,
    free: Receiver<Box<ChunkSlot>>,
    dropped: u64,
    thread: Option<JoinHandle<()>>,
}

impl Recorder {
    /// Starts the recorder thread writing into `folder`.
    pub fn start(folder: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(folder)?;
        let (filled_tx, filled_rx) = sync_channel::<Box<ChunkSlot>>(SLOTS);
        let (free_tx, free_rx) = sync_channel::<Box<ChunkSlot>>(SLOTS);
        for _ in 0..SLOTS {
            free_tx.send(ChunkSlot::new()).expect("receiver alive");
        }
        let folder = folder.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("inf-recorder".into())
            .spawn(move || record_loop(&folder, filled_rx, free_tx))?;
        Ok(Self {
            filled: Some(filled_tx),
            free: free_rx,
            dropped: 0,
            thread: Some(thread),
        })
    }

    /// A free slot, if one is back from the recorder; `None` counts a dropped record.
    pub fn slot(&mut self) -> Option<Box<ChunkSlot>> {
        let s = self.free.try_recv().ok();
        if s.is_none() {
            self.dropped += 1;
        }
        s
    }

    /// Hands a filled slot to the recorder thread.
    pub fn submit(&mut self, slot: Box<ChunkSlot>) {
        if let Some(tx) = &self.filled
            && tx.try_send(slot).is_err()
        {
            self.dropped += 1;
        }
    }

    /// Records dropped for want of a free slot.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.filled = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Path of the inference episode file of `episode` in `folder`.
pub fn episode_path(folder: &Path, episode: u64) -> PathBuf {
    folder.join(format!(
        "inference-{episode}.{}",
        shm_types::episode::EXTENSION
    ))
}

/// A new episode file for `episode`: `inference-<episode>.mcap`, or, when that exists (a
/// restarted inference process, an episode number used again), `inference-<episode>-<unix
/// ns>.mcap`. An earlier recording is never replaced.
fn create_episode_file(
    folder: &Path,
    episode: u64,
    meta: &EpisodeMeta,
) -> Result<EpisodeWriter, shm_types::episode::EpisodeError> {
    match EpisodeWriter::create_new(&episode_path(folder, episode), meta) {
        Err(shm_types::episode::EpisodeError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::AlreadyExists =>
        {
            let ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let path = folder.join(format!(
                "inference-{episode}-{ns}.{}",
                shm_types::episode::EXTENSION
            ));
            EpisodeWriter::create_new(&path, meta)
        }
        other => other,
    }
}

fn record_loop(folder: &Path, filled: Receiver<Box<ChunkSlot>>, free: SyncSender<Box<ChunkSlot>>) {
    let mut writer: Option<(u64, EpisodeWriter)> = None;
    let mut recorded: HashSet<u64> = HashSet::new();
    while let Ok(slot) = filled.recv() {
        if slot.episode != 0 {
            if writer.as_ref().is_none_or(|(e, _)| *e != slot.episode) {
                writer = None;
                recorded.clear();
                let meta = EpisodeMeta {
                    task: String::new(),
                    seed: slot.episode,
                    kind: EpisodeKind::Rollout,
                    outcome: None,
                    policy_id: slot.policy_id,
                    adapter_id: slot.adapter_id,
                    config_hash: String::new(),
                    labels: vec!["inference".into()],
                };
                match create_episode_file(folder, slot.episode, &meta) {
                    Ok(w) => writer = Some((slot.episode, w)),
                    Err(e) => eprintln!(
                        "inference: recording disabled for episode {}: {e}",
                        slot.episode
                    ),
                }
            }
            if let Some((_, w)) = writer.as_mut()
                && let Err(e) = write_slot(w, &slot, &mut recorded)
            {
                eprintln!("inference: recording chunk {} failed: {e}", slot.seq);
            }
        }
        if free.send(slot).is_err() {
            break;
        }
    }
}

fn write_slot(
    w: &mut EpisodeWriter,
    s: &ChunkSlot,
    recorded: &mut HashSet<u64>,
) -> Result<(), shm_types::episode::EpisodeError> {
    for (frame, proprio) in s.frames.iter().zip(s.proprio.iter()) {
        let stamp = frame.header.stamp_ns;
        if !recorded.insert(stamp) {
            continue;
        }
        w.observation(&ObservationRecord {
            stamp_ns: stamp,
            points: frame.valid().to_vec(),
            proprio: *proprio,
        })?;
    }
    let (guide, guide_weights) = ChunkRecord::guide_parts(&s.guide.rows, &s.guide.weights);
    w.chunk(&ChunkRecord {
        seq: s.seq,
        start_stamp_ns: s.start_stamp_ns,
        first_index: s.first_index,
        observation_stamp_ns: s.observation_stamp_ns,
        x0: s.x0.to_vec(),
        a_base: s.a_base.to_vec(),
        gate_alpha: s.gate_alpha,
        gate_open: s.gate_open,
        policy_id: s.policy_id,
        adapter_id: s.adapter_id,
        guide,
        guide_weights,
    })?;
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::episode::{Episode, Outcome, list_episodes};

    #[test]
    fn an_episode_number_used_again_gets_a_new_file_and_the_first_is_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        let meta = |seed| EpisodeMeta {
            task: "pick-place".into(),
            seed,
            kind: EpisodeKind::Rollout,
            outcome: None,
            policy_id: 1,
            adapter_id: 0,
            config_hash: String::new(),
            labels: vec!["inference".into()],
        };
        create_episode_file(&dir, 1, &meta(11))
            .unwrap()
            .finish(Outcome::Aborted)
            .unwrap();
        // A restarted inference process records episode 1 again.
        create_episode_file(&dir, 1, &meta(12))
            .unwrap()
            .finish(Outcome::Aborted)
            .unwrap();
        let files = list_episodes(&dir).unwrap();
        assert_eq!(files.len(), 2, "{files:?}");
        assert_eq!(
            Episode::read(&episode_path(&dir, 1)).unwrap().meta.seed,
            11,
            "the first recording is intact"
        );
    }
}
