//! Stages cached on disk: each stage's result is a JSON file holding the key it was computed
//! for, its wall time and its value. A run finds a stage whose file holds the same key and
//! takes it instead of running it again; a killed run thus picks up at the stage it was in.
//! Files are written to a temporary name and renamed, so a stage file is whole or absent.

use anyhow::Context;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How long a stage took and whether it came from the cache.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct StageTime {
    /// The stage's file name (without `.json`).
    pub stage: String,
    /// Wall time when it ran, s (from the cache: the time of the run that computed it).
    pub wall_s: f64,
    /// Whether this run took it from the cache.
    pub cached: bool,
}

#[derive(Serialize, serde::Deserialize)]
struct StageFile<T> {
    key: serde_json::Value,
    wall_s: f64,
    value: T,
}

/// A folder of stage files.
#[derive(Clone, Debug)]
pub struct Cache {
    dir: PathBuf,
    times: Vec<StageTime>,
}

impl Cache {
    /// A cache in `dir` (created).
    pub fn new(dir: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            times: Vec::new(),
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The stages met so far, in order.
    pub fn times(&self) -> &[StageTime] {
        &self.times
    }

    /// The stage `name`: its cached value when the file holds `key`, else `run()`'s, stored.
    /// A file that cannot be read or parsed, or holds another key, is recomputed (and
    /// replaced): a changed setting never reuses a stale result.
    pub fn stage<K: Serialize, T: Serialize + DeserializeOwned>(
        &mut self,
        name: &str,
        key: &K,
        run: impl FnOnce() -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let path = self.dir.join(format!("{name}.json"));
        let key = serde_json::to_value(key).context("serialising a stage key")?;
        if let Some(f) = read::<T>(&path).filter(|f| f.key == key) {
            self.times.push(StageTime {
                stage: name.to_string(),
                wall_s: f.wall_s,
                cached: true,
            });
            return Ok(f.value);
        }
        let start = Instant::now();
        let value = run().with_context(|| format!("stage {name}"))?;
        let wall_s = start.elapsed().as_secs_f64();
        let file = StageFile { key, wall_s, value };
        write_atomic(&path, &serde_json::to_vec_pretty(&file)?)?;
        self.times.push(StageTime {
            stage: name.to_string(),
            wall_s,
            cached: false,
        });
        Ok(file.value)
    }
}

fn read<T: DeserializeOwned>(path: &Path) -> Option<StageFile<T>> {
    let bytes = std::fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}
