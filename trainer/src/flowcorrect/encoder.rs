//! The frozen encoder for FlowCorrect: observation histories → condition tokens, with the
//! policy's own preprocessing (farthest-point downsampling to M points per frame, [−1, 1]
//! normalisation) and `encoder.onnx` in ONNX Runtime.

use super::command::Conditioner;
use crate::dataset::{Frame, Normalization, RawSample, TrainingSet};
use ort::session::Session;
use ort::value::Tensor;
use policy::package::{PolicyDims, PolicyPackage};
use shm_types::dims::H_PRED;
use shm_types::episode::ObservationRecord;

/// `encoder.onnx` of a policy package with the package's normalisation.
pub struct OrtConditioner {
    session: Session,
    norm: Normalization,
    dims: PolicyDims,
}

impl OrtConditioner {
    /// Opens the encoder of `package` with `threads` intra-op threads.
    pub fn new(package: &PolicyPackage, threads: usize) -> anyhow::Result<Self> {
        let norm = Normalization::from_stats(&package.manifest.normalization).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: normalisation statistics unusable",
                package.dir.display()
            )
        })?;
        Ok(Self {
            session: policy::runtime::session_from_memory(&package.encoder, threads)?,
            norm,
            dims: package.manifest.dims,
        })
    }
}

impl Conditioner for OrtConditioner {
    fn cond(&mut self, observations: &[ObservationRecord]) -> anyhow::Result<Vec<f32>> {
        let d = self.dims;
        let raw = RawSample {
            frames: observations
                .iter()
                .map(|o| Frame {
                    points: o.points.clone(),
                    proprio: o.proprio,
                })
                .collect(),
            actions: vec![[0.0; 10]; H_PRED],
        };
        let set = TrainingSet::from_samples(&[raw], &self.norm, d.points_per_frame)?;
        let out = self.session.run(ort::inputs![
            "points" => Tensor::from_array(([1, d.obs_frames, d.points_per_frame, 3], set.points))?,
            "proprio" => Tensor::from_array(([1, d.obs_frames, d.proprio_dim], set.proprio))?,
        ])?;
        let want = [1, d.cond_tokens as i64, d.cond_dim as i64];
        Ok(super::trunk::checked_output(&out, "cond", &want, "encoder")?.to_vec())
    }
}
