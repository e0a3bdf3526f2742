//! Episode files for Foxglove's 3D panel. Episode files are already MCAP with JSON messages
//! and JSON schemas, so Foxglove opens them as they are (plots and raw messages of `/meta`,
//! `/observation`, `/step`, `/chunk`). Its 3D panel, though, draws only its own schemas: this
//! export copies every record and adds
//! - `/points` (`foxglove.PointCloud`): each observation's point cloud, frame `base`;
//! - `/tcp` (`foxglove.PoseInFrame`): the executed TCP pose at each step;
//! - `/path/executed`, `/path/policy` (`foxglove.PosesInFrame`): the whole executed path and the
//!   policy's uncorrected path (a_base), at the episode's first stamp.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use serde_json::{Value, json};
use shm_types::Action;
use shm_types::episode::{Episode, ObservationRecord, Vec10};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const POSE: &str = r#"{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}"#;

fn point_cloud_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PointCloud","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{POSE},"point_stride":{{"type":"integer","minimum":0}},"fields":{{"type":"array","items":{{"type":"object","properties":{{"name":{{"type":"string"}},"offset":{{"type":"integer","minimum":0}},"type":{{"type":"integer"}}}}}}}},"data":{{"type":"string","contentEncoding":"base64"}}}}}}"#
    )
}

fn pose_in_frame_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{POSE}}}}}"#
    )
}

fn poses_in_frame_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PosesInFrame","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"poses":{{"type":"array","items":{POSE}}}}}}}"#
    )
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// The Foxglove pose of a policy-space vector (position, 6D rotation); `None` when the
/// rotation part is degenerate.
pub fn pose_json(v: &Vec10) -> Option<Value> {
    let a = Action::from_policy(v)?;
    let q = a.pose.rotation;
    let p = a.pose.position;
    Some(json!({
        "position": {"x": p.x, "y": p.y, "z": p.z},
        "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
    }))
}

fn identity_pose() -> Value {
    json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

/// What the export wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExportCounts {
    /// Point clouds.
    pub clouds: usize,
    /// TCP poses.
    pub poses: usize,
    /// Records copied from the episode.
    pub records: usize,
}

/// The MCAP writer of an export.
type McapWriter = mcap::Writer<BufWriter<std::fs::File>>;

/// The export's channel ids: the episode's own records and the Foxglove ones.
struct Channels {
    meta: u16,
    observation: u16,
    step: u16,
    chunk: u16,
    points: u16,
    tcp: u16,
    executed: u16,
    policy: u16,
}

impl Channels {
    /// Adds the channels (each with its schema) to `w`.
    fn add(w: &mut McapWriter) -> anyhow::Result<Self> {
        let mut channel = |topic: &str, schema_name: &str, schema: &str| -> anyhow::Result<u16> {
            let sid = w.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            Ok(w.add_channel(sid, topic, "json", &BTreeMap::new())?)
        };
        let raw = r#"{"type":"object"}"#;
        Ok(Self {
            meta: channel("/meta", "flowcorrect.EpisodeMeta", raw)?,
            observation: channel("/observation", "flowcorrect.Observation", raw)?,
            step: channel("/step", "flowcorrect.Step", raw)?,
            chunk: channel("/chunk", "flowcorrect.Chunk", raw)?,
            points: channel("/points", "foxglove.PointCloud", &point_cloud_schema())?,
            tcp: channel("/tcp", "foxglove.PoseInFrame", &pose_in_frame_schema())?,
            executed: channel(
                "/path/executed",
                "foxglove.PosesInFrame",
                &poses_in_frame_schema(),
            )?,
            policy: channel(
                "/path/policy",
                "foxglove.PosesInFrame",
                &poses_in_frame_schema(),
            )?,
        })
    }
}

/// The export under way: the writer, its channels, the last message's sequence number and
/// the counts so far.
struct Export {
    w: McapWriter,
    ch: Channels,
    seq: u32,
    counts: ExportCounts,
}

impl Export {
    /// Writes the JSON message `v` on channel `ch` at `stamp`.
    fn put(&mut self, ch: u16, stamp: u64, v: &Value) -> anyhow::Result<()> {
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: self.seq,
            log_time: stamp,
            publish_time: stamp,
        };
        self.w
            .write_to_known_channel(&header, &serde_json::to_vec(v)?)?;
        Ok(())
    }

    /// The whole executed path and the policy's uncorrected one, at `t0`.
    fn paths(&mut self, episode: &Episode, t0: u64) -> anyhow::Result<()> {
        let executed: Vec<Value> = episode
            .steps
            .iter()
            .filter_map(|s| pose_json(&s.executed))
            .collect();
        let policy: Vec<Value> = episode
            .steps
            .iter()
            .filter_map(|s| s.a_base.as_ref().and_then(pose_json))
            .collect();
        self.put(
            self.ch.executed,
            t0,
            &json!({"timestamp": time(t0), "frame_id": "base", "poses": executed}),
        )?;
        self.put(
            self.ch.policy,
            t0,
            &json!({"timestamp": time(t0), "frame_id": "base", "poses": policy}),
        )
    }

    /// Each observation as it is, and its point cloud.
    fn observations(&mut self, episode: &Episode) -> anyhow::Result<()> {
        for o in &episode.observations {
            self.put(self.ch.observation, o.stamp_ns, &serde_json::to_value(o)?)?;
            self.put(self.ch.points, o.stamp_ns, &point_cloud(o))?;
            self.counts.clouds += 1;
            self.counts.records += 1;
        }
        Ok(())
    }

    /// Each step as it is, and its executed TCP pose.
    fn steps(&mut self, episode: &Episode) -> anyhow::Result<()> {
        for s in &episode.steps {
            self.put(self.ch.step, s.stamp_ns, &serde_json::to_value(s)?)?;
            self.counts.records += 1;
            if let Some(p) = pose_json(&s.executed) {
                self.put(
                    self.ch.tcp,
                    s.stamp_ns,
                    &json!({"timestamp": time(s.stamp_ns), "frame_id": "base", "pose": p}),
                )?;
                self.counts.poses += 1;
            }
        }
        Ok(())
    }

    /// Each chunk as it is.
    fn chunks(&mut self, episode: &Episode) -> anyhow::Result<()> {
        for c in &episode.chunks {
            self.put(self.ch.chunk, c.start_stamp_ns, &serde_json::to_value(c)?)?;
            self.counts.records += 1;
        }
        Ok(())
    }
}

/// The `foxglove.PointCloud` of an observation: x, y, z as little-endian f32, frame `base`.
fn point_cloud(o: &ObservationRecord) -> Value {
    let mut bytes = Vec::with_capacity(o.points.len() * 12);
    for p in &o.points {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    json!({
        "timestamp": time(o.stamp_ns),
        "frame_id": "base",
        "pose": identity_pose(),
        "point_stride": 12,
        "fields": [
            {"name": "x", "offset": 0, "type": 7},
            {"name": "y", "offset": 4, "type": 7},
            {"name": "z", "offset": 8, "type": 7},
        ],
        "data": STANDARD.encode(&bytes),
    })
}

/// Writes `episode` with the Foxglove channels added to `out`.
pub fn export(episode: &Episode, out: &Path) -> anyhow::Result<ExportCounts> {
    let file = std::fs::File::create(out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .create(BufWriter::new(file))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let ch = Channels::add(&mut w)?;
    let mut x = Export {
        w,
        ch,
        seq: 0,
        counts: ExportCounts::default(),
    };
    let t0 = episode
        .observations
        .iter()
        .map(|o| o.stamp_ns)
        .chain(episode.steps.iter().map(|s| s.stamp_ns))
        .min()
        .unwrap_or(0);
    x.put(x.ch.meta, t0, &serde_json::to_value(&episode.meta)?)?;
    x.paths(episode, t0)?;
    x.observations(episode)?;
    x.steps(episode)?;
    x.chunks(episode)?;
    x.w.finish()?;
    Ok(x.counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::episode::{EpisodeKind, EpisodeMeta, EpisodeWriter, Outcome, StepRecord};

    #[test]
    fn adds_foxglove_channels_that_decode() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let src = dir.join("ep.mcap");
        let meta = EpisodeMeta {
            task: "pick-place".into(),
            seed: 1,
            kind: EpisodeKind::Rollout,
            outcome: None,
            policy_id: 1,
            adapter_id: 0,
            config_hash: String::new(),
            labels: vec![],
        };
        let mut w = EpisodeWriter::create(&src, &meta).unwrap();
        w.observation(&ObservationRecord {
            stamp_ns: 5,
            points: vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
            proprio: [0.0; 10],
        })
        .unwrap();
        let top_down = [0.0, -0.7, 0.3, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0];
        w.step(&StepRecord {
            stamp_ns: 10,
            executed: top_down,
            a_base: Some(top_down),
            offset: None,
            offset_gripper: None,
            a_corr: None,
            mask: false,
            chunk_seq: 0,
            index_in_chunk: 0,
            measured: None,
            control: None,
        })
        .unwrap();
        w.finish(Outcome::Success).unwrap();
        let ep = Episode::read(&src).unwrap();
        let out = dir.join("fox.mcap");
        let c = export(&ep, &out).unwrap();
        assert_eq!(
            c,
            ExportCounts {
                clouds: 1,
                poses: 1,
                records: 2
            }
        );
        let bytes = std::fs::read(&out).unwrap();
        let mut cloud = None;
        let mut schemas = std::collections::BTreeSet::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            schemas.insert(schema.name.clone());
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(m.channel.message_encoding, "json");
            if m.channel.topic == "/points" {
                cloud = Some(serde_json::from_slice::<Value>(&m.data).unwrap());
            }
        }
        for s in [
            "foxglove.PointCloud",
            "foxglove.PoseInFrame",
            "foxglove.PosesInFrame",
            "flowcorrect.Step",
        ] {
            assert!(schemas.contains(s), "{s} missing: {schemas:?}");
        }
        let cloud = cloud.unwrap();
        let data = STANDARD.decode(cloud["data"].as_str().unwrap()).unwrap();
        assert_eq!(data.len(), 24);
        assert_eq!(f32::from_le_bytes(data[12..16].try_into().unwrap()), 0.4);
        assert_eq!(cloud["point_stride"], 12);
        // The top-down tool: the quaternion is a half turn about x.
        let pose = pose_json(&top_down).unwrap();
        assert!((pose["orientation"]["x"].as_f64().unwrap().abs() - 1.0).abs() < 1e-9);
    }
}
