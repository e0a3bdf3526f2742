//! Episodes on disk (design brief §10): one MCAP file per episode, one format for
//! demonstrations, rollouts and corrected rollouts.
//!
//! Channels (JSON messages, each with a JSON Schema, so any MCAP reader and Foxglove decode
//! them): `/meta` (at start and again at the end with the outcome), `/observation` (10 Hz: point
//! cloud as base64 little-endian f32 triples, proprio), `/step` (10 Hz: executed action and, for
//! policy rollouts, a_base, offset b, a_corr, mask, chunk seq, index in chunk), `/chunk` (per
//! chunk: seq, start stamp, x0, a_base, gate α, ids).
//!
//! Crash safety: records are written unchunked, straight to the file, and flushed on
//! [`EpisodeWriter::flush`]; a reader of a file whose writer was killed gets every record up to
//! the last complete one and [`Episode::truncated`] set.

mod reader;
mod records;
mod writer;

pub use reader::{Episode, list_episodes};
pub use records::{
    ChunkRecord, EpisodeKind, EpisodeMeta, ObservationRecord, Outcome, StepControl, StepRecord,
    Vec10,
};
pub use writer::EpisodeWriter;

/// Topic of the meta channel.
pub const TOPIC_META: &str = "/meta";
/// Topic of the observation channel.
pub const TOPIC_OBSERVATION: &str = "/observation";
/// Topic of the step channel.
pub const TOPIC_STEP: &str = "/step";
/// Topic of the chunk channel.
pub const TOPIC_CHUNK: &str = "/chunk";
/// File extension of episode files.
pub const EXTENSION: &str = "mcap";

/// What can go wrong reading or writing an episode.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP container is malformed (beyond a truncated tail).
    #[error("{path}: not a readable MCAP episode: {message}")]
    Container {
        /// The file.
        path: std::path::PathBuf,
        /// What the MCAP reader said.
        message: String,
    },
    /// A message does not decode as its channel's record.
    #[error("{path}: bad {topic} record #{index}: {message}")]
    Record {
        /// The file.
        path: std::path::PathBuf,
        /// Channel topic.
        topic: String,
        /// Index of the message on that channel.
        index: usize,
        /// The decoder's message.
        message: String,
    },
    /// No meta record: not an episode of this format.
    #[error("{path}: no /meta record (not a FlowCorrect episode)")]
    NoMeta {
        /// The file.
        path: std::path::PathBuf,
    },
}
