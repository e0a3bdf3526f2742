//! Reading an episode file, including one whose writer was killed.

use super::records::{ChunkRecord, EpisodeMeta, ObservationRecord, StepRecord};
use super::{EXTENSION, EpisodeError, TOPIC_CHUNK, TOPIC_META, TOPIC_OBSERVATION, TOPIC_STEP};
use std::path::{Path, PathBuf};

/// Everything an episode file holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The file.
    pub path: PathBuf,
    /// The newest meta record (the final one, with the outcome, when the writer finished).
    pub meta: EpisodeMeta,
    /// Observations in file order.
    pub observations: Vec<ObservationRecord>,
    /// Steps in file order.
    pub steps: Vec<StepRecord>,
    /// Chunks in file order.
    pub chunks: Vec<ChunkRecord>,
    /// Whether the file ends before its footer (the writer did not finish).
    pub truncated: bool,
}

fn decode<T: for<'de> serde::Deserialize<'de>>(
    path: &Path,
    topic: &str,
    index: usize,
    data: &[u8],
) -> Result<T, EpisodeError> {
    serde_json::from_slice(data).map_err(|e| EpisodeError::Record {
        path: path.to_path_buf(),
        topic: topic.to_owned(),
        index,
        message: e.to_string(),
    })
}

impl Episode {
    /// Reads an episode. A truncated tail (killed writer) is tolerated: every complete record
    /// before it is returned and `truncated` is set. Anything else malformed is an error.
    pub fn read(path: &Path) -> Result<Self, EpisodeError> {
        let bytes = std::fs::read(path).map_err(|source| EpisodeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Reads an episode from its bytes (`path` is for messages).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, EpisodeError> {
        let container = |message: String| EpisodeError::Container {
            path: path.to_path_buf(),
            message,
        };
        let (bytes, cut) = checked_records(bytes).map_err(container)?;
        let stream = mcap::MessageStream::new_with_options(
            bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .map_err(|e| container(e.to_string()))?;
        let mut meta = None;
        let (mut observations, mut steps, mut chunks) = (Vec::new(), Vec::new(), Vec::new());
        let mut truncated = cut;
        for msg in stream {
            let msg = match msg {
                Ok(m) => m,
                Err(mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc) => {
                    truncated = true;
                    break;
                }
                Err(e) => return Err(container(e.to_string())),
            };
            match msg.channel.topic.as_str() {
                TOPIC_META => meta = Some(decode::<EpisodeMeta>(path, TOPIC_META, 0, &msg.data)?),
                TOPIC_OBSERVATION => observations.push(decode(
                    path,
                    TOPIC_OBSERVATION,
                    observations.len(),
                    &msg.data,
                )?),
                TOPIC_STEP => steps.push(decode(path, TOPIC_STEP, steps.len(), &msg.data)?),
                TOPIC_CHUNK => chunks.push(decode(path, TOPIC_CHUNK, chunks.len(), &msg.data)?),
                _ => {}
            }
        }
        if !truncated && !bytes.ends_with(mcap::MAGIC) {
            truncated = true;
        }
        let meta = meta.ok_or_else(|| EpisodeError::NoMeta {
            path: path.to_path_buf(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            meta,
            observations,
            steps,
            chunks,
            truncated,
        })
    }
}

/// Episode files (`*.mcap`) directly inside `dir`, sorted by name.
pub fn list_episodes(dir: &Path) -> Result<Vec<PathBuf>, EpisodeError> {
    let rd = std::fs::read_dir(dir).map_err(|source| EpisodeError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == EXTENSION))
        .collect();
    v.sort();
    Ok(v)
}

/// MCAP's file magic.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The record opcodes an episode file holds (header, footer, schema, channel, message,
/// statistics, summary offset, data end): what [`super::EpisodeWriter`] writes.
const OPCODES: [u8; 8] = [0x01, 0x02, 0x03, 0x04, 0x05, 0x0B, 0x0E, 0x0F];

/// Walks the file's top-level records before the MCAP reader sees them, so that a crafted file
/// is an error or a truncated tail, never a panic or a huge allocation inside the mcap crate
/// (which adds a record's length to its header size unchecked, and allocates a string by its
/// length prefix before it checks the record holds it):
/// - a record whose length runs past the end is a truncated tail: the prefix before it is
///   returned, with `true`;
/// - a record of another kind than [`OPCODES`] (chunks, attachments, indexes) is refused;
/// - in header, schema, channel and statistics records every length-prefixed field must lie
///   inside its record.
fn checked_records(bytes: &[u8]) -> Result<(&[u8], bool), String> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err("no MCAP magic at the start".into());
    }
    let mut pos = MAGIC.len();
    while bytes.len() - pos >= 9 {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let left = (bytes.len() - pos - 9) as u64;
        if len > left {
            return Ok((&bytes[..pos], true));
        }
        if !OPCODES.contains(&op) {
            return Err(format!(
                "record of kind {op:#04x} at byte {pos}: episode files have none"
            ));
        }
        let body = &bytes[pos + 9..pos + 9 + len as usize];
        fields_inside(op, body).map_err(|what| format!("record at byte {pos}: {what}"))?;
        pos += 9 + len as usize;
    }
    Ok((bytes, false))
}

/// Checks the length-prefixed fields of one record body lie inside it.
fn fields_inside(op: u8, body: &[u8]) -> Result<(), &'static str> {
    let mut c = Cursor { body, at: 0 };
    match op {
        // Header: profile, library.
        0x01 => {
            c.prefixed()?;
            c.prefixed()?;
        }
        // Schema: id, name, encoding, data.
        0x03 => {
            c.skip(2)?;
            c.prefixed()?;
            c.prefixed()?;
            c.prefixed()?;
        }
        // Channel: id, schema id, topic, message encoding, metadata map of string pairs.
        0x04 => {
            c.skip(4)?;
            c.prefixed()?;
            c.prefixed()?;
            let map = c.prefixed()?;
            let mut m = Cursor { body: map, at: 0 };
            while m.at < map.len() {
                m.prefixed()?;
                m.prefixed()?;
            }
        }
        // Statistics: counts and times, then the per-channel message counts.
        0x0B => {
            c.skip(8 + 2 + 4 + 4 + 4 + 4 + 8 + 8)?;
            c.prefixed()?;
        }
        _ => {}
    }
    Ok(())
}

/// Reads through a record body, checking every length against what is left.
struct Cursor<'a> {
    body: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn skip(&mut self, n: usize) -> Result<&'a [u8], &'static str> {
        if self.body.len() - self.at < n {
            return Err("a field runs past its record");
        }
        let field = &self.body[self.at..self.at + n];
        self.at += n;
        Ok(field)
    }

    /// A u32 length and that many bytes (returned).
    fn prefixed(&mut self) -> Result<&'a [u8], &'static str> {
        let n = self.skip(4)?;
        let n = u32::from_le_bytes(n.try_into().expect("4 bytes"));
        self.skip(n as usize)
    }
}
