//! Writing an episode file.

use super::records::{ChunkRecord, EpisodeMeta, ObservationRecord, Outcome, StepRecord, schema};
use super::{EpisodeError, TOPIC_CHUNK, TOPIC_META, TOPIC_OBSERVATION, TOPIC_STEP};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

const TOPICS: [&str; 4] = [TOPIC_META, TOPIC_OBSERVATION, TOPIC_STEP, TOPIC_CHUNK];

/// Appends records to one episode file. Not for the real-time thread: it serialises JSON and
/// writes files (rt-loop hands it records through a queue).
pub struct EpisodeWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    channels: [u16; 4],
    sequence: [u32; 4],
    meta: EpisodeMeta,
    last_stamp_ns: u64,
    finished: bool,
}

impl EpisodeWriter {
    /// Creates (or replaces) the episode file at `path` and writes its meta record.
    pub fn create(path: &Path, meta: &EpisodeMeta) -> Result<Self, EpisodeError> {
        Self::open(path, meta, false)
    }

    /// Creates the episode file at `path`, which must not exist yet (an `Io` error of kind
    /// `AlreadyExists` otherwise: nothing recorded earlier is replaced).
    pub fn create_new(path: &Path, meta: &EpisodeMeta) -> Result<Self, EpisodeError> {
        Self::open(path, meta, true)
    }

    fn open(path: &Path, meta: &EpisodeMeta, new: bool) -> Result<Self, EpisodeError> {
        let io = |source| EpisodeError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let file = if new {
            std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
                .map_err(io)?
        } else {
            File::create(path).map_err(io)?
        };
        let container = |e: mcap::McapError| EpisodeError::Container {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut mcap = mcap::WriteOptions::new()
            .use_chunks(false)
            .compression(None)
            .profile("")
            .library(concat!("flowcorrect-rs ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(container)?;
        let mut channels = [0u16; 4];
        for (i, topic) in TOPICS.iter().enumerate() {
            let schema_id = mcap
                .add_schema(
                    topic.trim_start_matches('/'),
                    "jsonschema",
                    schema(topic).as_bytes(),
                )
                .map_err(container)?;
            channels[i] = mcap
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(container)?;
        }
        let mut w = Self {
            path: path.to_path_buf(),
            mcap,
            channels,
            sequence: [0; 4],
            meta: meta.clone(),
            last_stamp_ns: 0,
            finished: false,
        };
        w.write(0, 0, meta)?;
        w.flush()?;
        Ok(w)
    }

    fn write<T: Serialize>(
        &mut self,
        channel: usize,
        stamp_ns: u64,
        record: &T,
    ) -> Result<(), EpisodeError> {
        let data = serde_json::to_vec(record).expect("records serialise to JSON");
        self.last_stamp_ns = self.last_stamp_ns.max(stamp_ns);
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[channel],
            sequence: self.sequence[channel],
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.sequence[channel] += 1;
        self.mcap
            .write_to_known_channel(&header, &data)
            .map_err(|e| EpisodeError::Container {
                path: self.path.clone(),
                message: e.to_string(),
            })
    }

    /// Appends an observation.
    pub fn observation(&mut self, r: &ObservationRecord) -> Result<(), EpisodeError> {
        self.write(1, r.stamp_ns, r)
    }

    /// Appends a step.
    pub fn step(&mut self, r: &StepRecord) -> Result<(), EpisodeError> {
        self.write(2, r.stamp_ns, r)
    }

    /// Appends a chunk.
    pub fn chunk(&mut self, r: &ChunkRecord) -> Result<(), EpisodeError> {
        self.write(3, r.start_stamp_ns, r)
    }

    /// Pushes everything written so far to the file: after this, a killed writer loses nothing
    /// written before.
    pub fn flush(&mut self) -> Result<(), EpisodeError> {
        self.mcap.flush().map_err(|e| EpisodeError::Container {
            path: self.path.clone(),
            message: e.to_string(),
        })
    }

    /// Path of the file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the final meta record with the outcome and closes the file (summary and footer).
    pub fn finish(mut self, outcome: Outcome) -> Result<PathBuf, EpisodeError> {
        self.meta.outcome = Some(outcome);
        let meta = self.meta.clone();
        self.write(0, self.last_stamp_ns, &meta)?;
        self.finished = true;
        self.mcap.finish().map_err(|e| EpisodeError::Container {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        Ok(self.path.clone())
    }
}

impl Drop for EpisodeWriter {
    fn drop(&mut self) {
        if !self.finished {
            // An unfinished episode keeps what was written; mcap's own drop writes the footer.
            let _ = self.mcap.flush();
        }
    }
}
