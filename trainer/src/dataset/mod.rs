//! Training data of the base policy: observation/action-chunk samples, their [−1, 1]
//! normalisation, and the dense tensors the training loop batches from.
//!
//! A [`RawSample`] is one observation history (K frames of points and proprio) and the action
//! chunk (H policy-space actions) to predict from it, in physical units. Demonstration episodes
//! are cut into such samples by [`demonstrations`]; FlowCorrect's correction samples are joined
//! from rollouts by [`corrections`]; the retrain baseline builds them from
//! corrections. [`Normalization`] is fitted on samples and stored in the policy package;
//! [`TrainingSet`] holds the downsampled, normalised samples.

pub mod corrections;
pub mod demonstrations;
pub mod downsample;

use downsample::farthest_point_sample;
use policy::package::NormalizationStats;
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, PROPRIO_DIM};
use shm_types::normalization::{FIT_MIN_RANGE, Normalizer};

/// One observation frame in physical units.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Points, m, robot base frame (any count).
    pub points: Vec<[f32; 3]>,
    /// Proprioception (policy-space TCP pose and gripper).
    pub proprio: [f32; PROPRIO_DIM],
}

/// Why a [`RawSample`] cannot be trained on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SampleError {
    /// The sample does not hold K frames and H actions.
    #[error(
        "sample has {frames} frames and {actions} actions, need {} and {}",
        K_OBS,
        H_PRED
    )]
    Counts {
        /// Frames it holds.
        frames: usize,
        /// Actions it holds.
        actions: usize,
    },
    /// A point, proprio or action value is NaN or infinite.
    #[error("sample holds non-finite values")]
    NonFinite,
}

/// Why [`TrainingSet::from_samples`] refused its input.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrainingSetError {
    /// One of the samples is unusable (the cause says why).
    #[error("sample {index}")]
    Sample {
        /// Its position in the input.
        index: usize,
        /// What is wrong with it.
        #[source]
        source: SampleError,
    },
}

/// An observation history and the action chunk that follows it.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSample {
    /// K frames, oldest first.
    pub frames: Vec<Frame>,
    /// H actions (policy space, not normalised), the first one at the oldest frame's time.
    pub actions: Vec<[f32; ACTION_DIM]>,
}

impl RawSample {
    /// Checks counts and finiteness.
    pub fn validate(&self) -> Result<(), SampleError> {
        if self.frames.len() != K_OBS || self.actions.len() != H_PRED {
            return Err(SampleError::Counts {
                frames: self.frames.len(),
                actions: self.actions.len(),
            });
        }
        let finite = self.frames.iter().all(|f| {
            f.proprio.iter().all(|v| v.is_finite())
                && f.points.iter().flatten().all(|v| v.is_finite())
        }) && self.actions.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(SampleError::NonFinite);
        }
        Ok(())
    }

    /// The same sample with every frame farthest-point downsampled to `m` points.
    pub fn downsampled(&self, m: usize) -> RawSample {
        RawSample {
            frames: self
                .frames
                .iter()
                .map(|f| Frame {
                    points: farthest_point_sample(&f.points, m),
                    proprio: f.proprio,
                })
                .collect(),
            actions: self.actions.clone(),
        }
    }
}

/// Per-dimension [−1, 1] normalisation of actions, proprio and point xyz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalization {
    /// Actions.
    pub action: Normalizer<ACTION_DIM>,
    /// Proprio.
    pub proprio: Normalizer<PROPRIO_DIM>,
    /// Point xyz.
    pub point: Normalizer<3>,
}

impl Normalization {
    /// Fitted on (downsampled) samples; `None` when there are none or values are not finite.
    /// Action and proprio ranges narrower than [`FIT_MIN_RANGE`] are widened to it, so a
    /// dimension that barely moves in the demonstrations does not turn tracking noise into
    /// inputs far outside [−1, 1] (nor pass the network's residual noise through unscaled).
    pub fn fit(samples: &[RawSample]) -> Option<Self> {
        Some(Self {
            action: Normalizer::fit(samples.iter().flat_map(|s| s.actions.iter()))?
                .widened(FIT_MIN_RANGE),
            proprio: Normalizer::fit(
                samples
                    .iter()
                    .flat_map(|s| s.frames.iter().map(|f| &f.proprio)),
            )?
            .widened(FIT_MIN_RANGE),
            point: Normalizer::fit(
                samples
                    .iter()
                    .flat_map(|s| s.frames.iter().flat_map(|f| f.points.iter())),
            )?,
        })
    }

    /// The statistics as the policy package records them.
    pub fn to_stats(&self) -> NormalizationStats {
        NormalizationStats {
            action_min: self.action.min.to_vec(),
            action_max: self.action.max.to_vec(),
            proprio_min: self.proprio.min.to_vec(),
            proprio_max: self.proprio.max.to_vec(),
            point_min: self.point.min.to_vec(),
            point_max: self.point.max.to_vec(),
        }
    }

    /// From a package's statistics; `None` when lengths or bounds are wrong.
    pub fn from_stats(s: &NormalizationStats) -> Option<Self> {
        Some(Self {
            action: Normalizer::new(
                s.action_min.as_slice().try_into().ok()?,
                s.action_max.as_slice().try_into().ok()?,
            )?,
            proprio: Normalizer::new(
                s.proprio_min.as_slice().try_into().ok()?,
                s.proprio_max.as_slice().try_into().ok()?,
            )?,
            point: Normalizer::new(
                s.point_min.as_slice().try_into().ok()?,
                s.point_max.as_slice().try_into().ok()?,
            )?,
        })
    }
}

/// Downsampled, normalised samples as dense row-major arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainingSet {
    /// Points per frame M.
    pub points_per_frame: usize,
    /// `[N, K, M, 3]`.
    pub points: Vec<f32>,
    /// `[N, K, P]`.
    pub proprio: Vec<f32>,
    /// `[N, H, A]`.
    pub actions: Vec<f32>,
}

impl TrainingSet {
    /// Downsamples each frame to `m` points and normalises with `norm`.
    pub fn from_samples(
        samples: &[RawSample],
        norm: &Normalization,
        m: usize,
    ) -> Result<Self, TrainingSetError> {
        let mut set = TrainingSet {
            points_per_frame: m,
            ..Self::default()
        };
        for (index, s) in samples.iter().enumerate() {
            s.validate()
                .map_err(|source| TrainingSetError::Sample { index, source })?;
            let s = if s.frames.iter().all(|f| f.points.len() == m) {
                s.clone()
            } else {
                s.downsampled(m)
            };
            for f in &s.frames {
                for p in &f.points {
                    set.points.extend_from_slice(&norm.point.normalize(p));
                }
                set.proprio
                    .extend_from_slice(&norm.proprio.normalize(&f.proprio));
            }
            for a in &s.actions {
                set.actions.extend_from_slice(&norm.action.normalize(a));
            }
        }
        Ok(set)
    }

    /// Number of samples N.
    pub fn len(&self) -> usize {
        self.actions.len() / (H_PRED * ACTION_DIM)
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
