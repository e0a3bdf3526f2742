//! The trainer's progress file: what `trainer correct --progress FILE` reports while it runs
//! and when it ends, for a supervisor (the demo) that waits on the training without parsing
//! its log. The file is JSON, replaced atomically (written beside it, then renamed), so a
//! reader always sees one whole report.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the training is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingStage {
    /// Loading the episodes and conditioning every sample on the frozen encoder.
    Loading,
    /// Stage 1: the LoRA flow edit.
    FlowEdit,
    /// Stage 2: the gate.
    Gate,
    /// Writing the adapter package.
    Writing,
    /// The package is written (and announced when asked); [`TrainerProgress::adapter`] says
    /// where.
    Done,
}

/// The adapter package a finished training wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WrittenAdapter {
    /// Package folder.
    pub path: PathBuf,
    /// Adapter version.
    pub version: u32,
    /// sha256 of its `adapter.toml`, hex.
    pub sha256: String,
}

/// One progress report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainerProgress {
    /// Current stage.
    pub stage: TrainingStage,
    /// Epochs finished in the current stage.
    pub epoch: usize,
    /// Epochs of the current stage (0 outside the two training stages).
    pub epochs: usize,
    /// Epochs finished over both stages.
    pub done_epochs: usize,
    /// Epochs of both stages together.
    pub total_epochs: usize,
    /// Seconds since the trainer started.
    pub elapsed_s: f64,
    /// Seconds after the start at which the epochs began (loading and conditioning the
    /// samples came before); `None` while loading.
    pub epochs_started_s: Option<f64>,
    /// Mean loss of the last epoch (`None` before the first, or when not finite).
    pub loss: Option<f64>,
    /// The package, once written.
    pub adapter: Option<WrittenAdapter>,
}

impl TrainerProgress {
    /// Seconds the training still needs at its pace so far, loading left out (`None` before
    /// the first epoch).
    pub fn remaining_s(&self) -> Option<f64> {
        let began = self.epochs_started_s?;
        if self.done_epochs == 0 || self.total_epochs == 0 {
            return None;
        }
        let spent = (self.elapsed_s - began).max(0.0);
        let per_epoch = spent / self.done_epochs as f64;
        Some(per_epoch * self.total_epochs.saturating_sub(self.done_epochs) as f64)
    }

    /// Writes the report to `path` atomically (a sibling file, then a rename).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        std::fs::write(&tmp, json)?;
        std::fs::rename(&tmp, path)
    }

    /// Reads the report at `path`; `Ok(None)` when there is none yet.
    pub fn read(path: &Path) -> Result<Option<Self>, ProgressReadError> {
        match std::fs::read(path) {
            Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|source| {
                ProgressReadError::Parse {
                    path: path.to_path_buf(),
                    source,
                }
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(ProgressReadError::Io {
                path: path.to_path_buf(),
                source,
            }),
        }
    }
}

/// Why a progress file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ProgressReadError {
    /// The file exists but could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a progress report.
    #[error("{path}: not a trainer progress report: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_round_trips_and_estimates_what_is_left() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("progress.json");
        assert!(TrainerProgress::read(&path).unwrap().is_none());
        let p = TrainerProgress {
            stage: TrainingStage::FlowEdit,
            epoch: 50,
            epochs: 200,
            done_epochs: 50,
            total_epochs: 500,
            elapsed_s: 12.0,
            epochs_started_s: Some(2.0),
            loss: Some(0.25),
            adapter: None,
        };
        p.write(&path).unwrap();
        assert_eq!(TrainerProgress::read(&path).unwrap(), Some(p.clone()));
        // 10 s of training for 50 epochs: 450 left take 90 s.
        assert_eq!(p.remaining_s(), Some(90.0));
        let loading = TrainerProgress {
            epochs_started_s: None,
            ..p.clone()
        };
        assert_eq!(loading.remaining_s(), None);
        std::fs::write(&path, b"{").unwrap();
        assert!(matches!(
            TrainerProgress::read(&path),
            Err(ProgressReadError::Parse { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
