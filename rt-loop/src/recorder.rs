//! The recorder: the loop pushes fixed-size items (executed steps, accepted chunks) into a
//! lock-free single-producer single-consumer queue (heapless); a recorder thread takes them
//! out, converts them into episode records and writes them (`shm_types::episode`). The loop
//! never blocks on it: a full queue drops the item and counts the drop.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::Duration;

use heapless::spsc::{Consumer, Producer, Queue};
use shm_types::Action;
use shm_types::episode::{ChunkRecord, EpisodeMeta, EpisodeWriter, Outcome, StepRecord};
use shm_types::inference_to_rt::ActionChunk;

use crate::control_core::StepSample;

/// Capacity of the record queue (items). At 10 steps and one chunk a second this is many
/// seconds of slack for a stalled disk.
pub const RECORD_QUEUE_CAPACITY: usize = 256;

/// One item for the recorder.
#[derive(Clone, Copy, Debug)]
#[allow(clippy::large_enum_variant)] // fixed-size slots are the point: no boxing on the loop
pub enum RecordItem {
    /// An executed action step.
    Step(StepSample),
    /// A chunk the loop accepted.
    Chunk(ActionChunk),
}

/// The queue between loop and recorder.
pub type RecordQueue = Queue<RecordItem, RECORD_QUEUE_CAPACITY>;

/// A new, empty queue on the heap (it is large); allocate it before the loop starts.
pub fn new_queue() -> Box<RecordQueue> {
    Box::new(Queue::new())
}

/// The loop's end of the queue.
pub struct RecordSink<'q> {
    producer: Producer<'q, RecordItem>,
    /// Items dropped because the queue was full.
    pub dropped: u64,
    /// Items pushed.
    pub pushed: u64,
}

impl<'q> RecordSink<'q> {
    /// Wraps the producer half.
    pub fn new(producer: Producer<'q, RecordItem>) -> Self {
        Self {
            producer,
            dropped: 0,
            pushed: 0,
        }
    }

    /// Pushes an item without blocking; a full queue drops it.
    pub fn push(&mut self, item: RecordItem) {
        match self.producer.enqueue(item) {
            Ok(()) => self.pushed += 1,
            Err(_) => self.dropped += 1,
        }
    }
}

fn policy(a: &Action) -> [f32; 10] {
    a.to_policy()
}

/// The episode step record of a step sample.
pub fn step_record(s: &StepSample) -> StepRecord {
    let corrected = s.mask;
    StepRecord {
        stamp_ns: s.stamp_ns,
        executed: policy(&s.executed),
        a_base: Some(policy(&s.a_base)),
        offset: Some(s.offset.to_vector().into()),
        offset_gripper: s.offset.gripper,
        a_corr: Some(policy(if corrected { &s.a_corr } else { &s.a_base })),
        mask: corrected,
        chunk_seq: s.chunk_seq,
        index_in_chunk: s.index_in_chunk,
        measured: Some(policy(&s.measured)),
        control: Some(s.control),
    }
}

/// The episode chunk record of an accepted chunk.
pub fn chunk_record(c: &ActionChunk) -> ChunkRecord {
    let (guide, guide_weights) = ChunkRecord::guide_parts(&c.guide, &c.guide_weights);
    ChunkRecord {
        seq: c.request_seq,
        start_stamp_ns: c.start_stamp_ns,
        first_index: c.first_index,
        observation_stamp_ns: c.observation_stamp_ns,
        x0: c.x0.to_vec(),
        a_base: c
            .actions
            .iter()
            .map(|w| w.to_action().to_policy())
            .collect(),
        gate_alpha: c.gate_alpha,
        gate_open: c.gate_open != 0,
        policy_id: c.policy_id,
        adapter_id: c.adapter_id,
        guide,
        guide_weights,
    }
}

/// What the recorder thread did.
#[derive(Clone, Debug, Default)]
pub struct RecorderReport {
    /// The episode file, when one was written.
    pub path: Option<PathBuf>,
    /// Steps written.
    pub steps: u64,
    /// Chunks written.
    pub chunks: u64,
    /// The first write error, if any (writing stopped there; the loop was not affected).
    pub error: Option<String>,
}

/// Tells the recorder thread to finish, with the episode's outcome.
#[derive(Clone, Debug, Default)]
pub struct RecorderControl(Arc<AtomicU8>);

impl RecorderControl {
    /// A control for a recorder that keeps running.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the recorder to drain the queue and finish the episode with `outcome`.
    pub fn finish(&self, outcome: Outcome) {
        let code = match outcome {
            Outcome::Success => 1,
            Outcome::Failure => 2,
            Outcome::Aborted => 3,
        };
        self.0.store(code, Ordering::Release);
    }

    fn outcome(&self) -> Option<Outcome> {
        match self.0.load(Ordering::Acquire) {
            1 => Some(Outcome::Success),
            2 => Some(Outcome::Failure),
            3 => Some(Outcome::Aborted),
            _ => None,
        }
    }
}

/// Runs the recorder until [`RecorderControl::finish`], then drains the queue and finishes the
/// episode. Meant for its own (non-real-time) thread.
pub fn run_recorder(
    mut consumer: Consumer<'_, RecordItem>,
    path: PathBuf,
    meta: EpisodeMeta,
    control: RecorderControl,
) -> RecorderReport {
    let mut report = RecorderReport::default();
    let mut writer = match EpisodeWriter::create(&path, &meta) {
        Ok(w) => Some(w),
        Err(e) => {
            report.error = Some(e.to_string());
            None
        }
    };
    loop {
        let stopping = control.outcome();
        let mut wrote = false;
        while let Some(item) = consumer.dequeue() {
            let Some(w) = writer.as_mut() else { continue };
            let result = match &item {
                RecordItem::Step(s) => w.step(&step_record(s)).map(|_| report.steps += 1),
                RecordItem::Chunk(c) => w.chunk(&chunk_record(c)).map(|_| report.chunks += 1),
            };
            if let Err(e) = result {
                report.error = Some(e.to_string());
                writer = None;
            }
            wrote = true;
        }
        if wrote
            && let Some(w) = writer.as_mut()
            && let Err(e) = w.flush()
        {
            report.error = Some(e.to_string());
            writer = None;
        }
        if let Some(outcome) = stopping {
            if let Some(w) = writer {
                match w.finish(outcome) {
                    Ok(p) => report.path = Some(p),
                    Err(e) => report.error = Some(e.to_string()),
                }
            }
            return report;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
