//! The records of an episode and their JSON forms.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A policy-space vector: position (3), 6D rotation (6), gripper (1); not normalised.
pub type Vec10 = [f32; 10];

/// What an episode is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeKind {
    /// A (scripted or teleoperated) expert demonstration.
    Demonstration,
    /// A policy rollout without corrections.
    Rollout,
    /// A policy rollout during which a person (or the teacher) corrected the robot.
    CorrectedRollout,
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The task's success rule held at the end.
    Success,
    /// It did not.
    Failure,
    /// The episode was stopped before it could be judged.
    Aborted,
}

/// Episode metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Task name (for example `pick-place`).
    pub task: String,
    /// Seed of the scene (placement, noise).
    pub seed: u64,
    /// What the episode is.
    pub kind: EpisodeKind,
    /// Outcome; `None` until judged.
    #[serde(default)]
    pub outcome: Option<Outcome>,
    /// Id of the policy package (0 for demonstrations).
    #[serde(default)]
    pub policy_id: u64,
    /// Id of the adapter package (0 when none).
    #[serde(default)]
    pub adapter_id: u64,
    /// Hash of the configuration that produced the episode.
    #[serde(default)]
    pub config_hash: String,
    /// Free-form labels (position index, case name, …) to select episodes by.
    #[serde(default)]
    pub labels: Vec<String>,
}

/// One observation frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservationRecord {
    /// Capture time, ns (monotonic or simulated).
    pub stamp_ns: u64,
    /// Points, m, robot base frame.
    pub points: Vec<[f32; 3]>,
    /// Proprioception: TCP pose and gripper as a policy-space vector.
    pub proprio: Vec10,
}

#[derive(Serialize, Deserialize)]
struct ObservationJson {
    stamp_ns: u64,
    point_count: usize,
    /// Base64 of little-endian f32 x, y, z per point.
    points: String,
    proprio: Vec10,
}

impl Serialize for ObservationRecord {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = Vec::with_capacity(self.points.len() * 12);
        for p in &self.points {
            for v in p {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        ObservationJson {
            stamp_ns: self.stamp_ns,
            point_count: self.points.len(),
            points: STANDARD.encode(&bytes),
            proprio: self.proprio,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for ObservationRecord {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let j = ObservationJson::deserialize(d)?;
        let bytes = STANDARD
            .decode(j.points.as_bytes())
            .map_err(D::Error::custom)?;
        // Checked: a crafted point_count must not overflow into a match.
        if j.point_count.checked_mul(12) != Some(bytes.len()) {
            return Err(D::Error::custom(format!(
                "point_count {} does not match {} bytes of points (12 a point)",
                j.point_count,
                bytes.len()
            )));
        }
        let f = |i: usize| f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let points = (0..j.point_count)
            .map(|k| [f(k * 12), f(k * 12 + 4), f(k * 12 + 8)])
            .collect();
        Ok(Self {
            stamp_ns: j.stamp_ns,
            points,
            proprio: j.proprio,
        })
    }
}

/// One executed action step (10 Hz).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Time the action was commanded, ns.
    pub stamp_ns: u64,
    /// The action executed (for a rollout: a_corr = a_base ⊕ b).
    pub executed: Vec10,
    /// The policy's action before correction.
    #[serde(default)]
    pub a_base: Option<Vec10>,
    /// The correction offset b as `[Δt; rotation vector]`.
    #[serde(default)]
    pub offset: Option<[f64; 6]>,
    /// Gripper override of the offset, if set.
    #[serde(default)]
    pub offset_gripper: Option<f64>,
    /// The corrected action a_base ⊕ b.
    #[serde(default)]
    pub a_corr: Option<Vec10>,
    /// Whether a correction was active (b not the identity).
    #[serde(default)]
    pub mask: bool,
    /// Sequence of the chunk the action came from.
    #[serde(default)]
    pub chunk_seq: u64,
    /// Index of the action in its chunk.
    #[serde(default)]
    pub index_in_chunk: u32,
    /// Measured TCP pose and gripper at the step, as a policy-space vector.
    #[serde(default)]
    pub measured: Option<Vec10>,
    /// How the 125 Hz command followed the corrected target since the previous step (rt-loop
    /// and the simulated-clock runner write it; absent in demonstrations and older files).
    #[serde(default)]
    pub control: Option<StepControl>,
}

/// The 125 Hz cycles behind one recorded step: how many there were, in how many the safety
/// envelope cut the command, and how far the command strayed from the corrected target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepControl {
    /// Control cycles since the previous recorded step, this step's first cycle included.
    pub cycles: u32,
    /// Of those, cycles in which the envelope clamped the command or the offset.
    pub clamped_cycles: u32,
    /// Largest distance between the commanded position and the corrected target (`a_corr`
    /// interpolated at 125 Hz) over those cycles, m.
    pub max_deviation_m: f64,
}

/// One action chunk as inference produced it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkRecord {
    /// Chunk (request) sequence.
    pub seq: u64,
    /// Time row `first_index` was due, ns (row k: `start + (k − first_index) · 0.1 s`).
    pub start_stamp_ns: u64,
    /// The row executed first (rows before it were in the past when the chunk arrived).
    #[serde(default)]
    pub first_index: u32,
    /// Stamp of the newest observation it was conditioned on, ns.
    #[serde(default)]
    pub observation_stamp_ns: u64,
    /// ODE starting noise, normalised policy space, H rows.
    pub x0: Vec<Vec10>,
    /// Policy output (denormalised), H rows.
    pub a_base: Vec<Vec10>,
    /// Gate α.
    pub gate_alpha: f32,
    /// Whether the gate chose the adapted head.
    pub gate_open: bool,
    /// Policy package id.
    pub policy_id: u64,
    /// Adapter package id (0 when none).
    pub adapter_id: u64,
    /// The seam guide the chunk was sampled under (normalised policy space, H rows), empty
    /// when it was sampled freely.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub guide: Vec<Vec10>,
    /// The guide's weight per row, empty when the chunk was sampled freely.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub guide_weights: Vec<f32>,
}

impl ChunkRecord {
    /// The guide and weights of a chunk as a wire chunk carries them: empty when no weight is
    /// positive.
    pub fn guide_parts(rows: &[Vec10], weights: &[f32]) -> (Vec<Vec10>, Vec<f32>) {
        if weights.iter().any(|w| *w > 0.0) {
            (rows.to_vec(), weights.to_vec())
        } else {
            (Vec::new(), Vec::new())
        }
    }
}

/// JSON Schema of each channel, written into the file for readers such as Foxglove.
pub(crate) fn schema(topic: &str) -> &'static str {
    match topic {
        super::TOPIC_META => {
            r#"{"type":"object","title":"flowcorrect.EpisodeMeta","properties":{"task":{"type":"string"},"seed":{"type":"integer"},"kind":{"type":"string","enum":["demonstration","rollout","corrected_rollout"]},"outcome":{"type":["string","null"]},"policy_id":{"type":"integer"},"adapter_id":{"type":"integer"},"config_hash":{"type":"string"},"labels":{"type":"array","items":{"type":"string"}}}}"#
        }
        super::TOPIC_OBSERVATION => {
            r#"{"type":"object","title":"flowcorrect.Observation","properties":{"stamp_ns":{"type":"integer"},"point_count":{"type":"integer"},"points":{"type":"string","contentEncoding":"base64","description":"little-endian f32 x,y,z per point, m, base frame"},"proprio":{"type":"array","items":{"type":"number"},"minItems":10,"maxItems":10}}}"#
        }
        super::TOPIC_STEP => {
            r#"{"type":"object","title":"flowcorrect.Step","properties":{"stamp_ns":{"type":"integer"},"executed":{"type":"array","items":{"type":"number"}},"a_base":{"type":["array","null"]},"offset":{"type":["array","null"]},"offset_gripper":{"type":["number","null"]},"a_corr":{"type":["array","null"]},"mask":{"type":"boolean"},"chunk_seq":{"type":"integer"},"index_in_chunk":{"type":"integer"},"measured":{"type":["array","null"]},"control":{"type":["object","null"],"properties":{"cycles":{"type":"integer"},"clamped_cycles":{"type":"integer"},"max_deviation_m":{"type":"number"}}}}}"#
        }
        _ => {
            r#"{"type":"object","title":"flowcorrect.Chunk","properties":{"seq":{"type":"integer"},"start_stamp_ns":{"type":"integer"},"first_index":{"type":"integer"},"observation_stamp_ns":{"type":"integer"},"x0":{"type":"array"},"a_base":{"type":"array"},"gate_alpha":{"type":"number"},"gate_open":{"type":"boolean"},"policy_id":{"type":"integer"},"adapter_id":{"type":"integer"},"guide":{"type":"array"},"guide_weights":{"type":"array"}}}"#
        }
    }
}
