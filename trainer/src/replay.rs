//! The replay invariant: every chunk of a recording, re-run through the policy package from its
//! logged x0 on the observation history the join gives it (each frame downsampled as the
//! inference process does), reproduces the logged actions — and, for an adapted chunk, the
//! logged gate α and decision with the adapter that made it. A recording that breaks it would
//! teach the adapter edits the policy never made; `trainer replay-check` reports the worst
//! deviation and every chunk that could not be checked.

use crate::dataset::corrections::{chunk_guide, history};
use crate::dataset::downsample::farthest_point_sample;
use anyhow::Context;
use policy::package::{AdapterPackage, PolicyPackage};
use policy::runner::{Adapter, ChunkMatrix, GateMode, Observation, PolicyRunner, Sample};
use shm_types::action::Action;
use shm_types::dims::{H_PRED, K_OBS};
use shm_types::episode::{ChunkRecord, Episode, list_episodes};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What a replay found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayReport {
    /// Chunks re-run and compared.
    pub checked: usize,
    /// Of those, adapted chunks (adapter id ≠ 0).
    pub adapted: usize,
    /// Largest |replayed − logged| over every action entry, both decoded as the robot receives
    /// them, policy units.
    pub worst_action: f32,
    /// Largest |replayed − logged| gate α.
    pub worst_alpha: f32,
    /// Where the worst action deviation is (`episode chunk seq`).
    pub worst_at: String,
    /// Adapted chunks whose gate decision differs from the logged one.
    pub gate_mismatches: Vec<String>,
    /// Chunks that could not be checked, with the reason.
    pub unchecked: Vec<String>,
    /// Chunks whose actions deviate by more than the tolerance, with the deviation.
    pub violations: Vec<(String, f32)>,
}

/// The policy and the adapters a recording may name, loaded once.
pub struct Replayer {
    runner: PolicyRunner,
    adapters: HashMap<u64, PathBuf>,
    threads: usize,
    loaded: u64,
}

impl Replayer {
    /// Loads the policy package and notes the id of each adapter package.
    pub fn new(policy: &Path, adapters: &[PathBuf], threads: usize) -> anyhow::Result<Self> {
        policy::runtime::init()?;
        let pkg = PolicyPackage::load(policy)
            .with_context(|| format!("loading policy package {}", policy.display()))?;
        let runner = PolicyRunner::new(&pkg, threads)?;
        let mut ids = HashMap::new();
        for dir in adapters {
            let a = AdapterPackage::load(dir)
                .with_context(|| format!("loading adapter package {}", dir.display()))?;
            ids.insert(a.id(), dir.clone());
        }
        Ok(Self {
            runner,
            adapters: ids,
            threads,
            loaded: 0,
        })
    }

    /// Puts the adapter with `id` (0: none) into the runner.
    fn use_adapter(&mut self, id: u64) -> anyhow::Result<bool> {
        if id == self.loaded {
            return Ok(true);
        }
        if id == 0 {
            self.runner.swap_adapter(None);
        } else {
            let Some(dir) = self.adapters.get(&id) else {
                return Ok(false);
            };
            let pkg = AdapterPackage::load(dir)?;
            let a = Adapter::new(&pkg, self.runner.dims(), self.threads)?;
            self.runner.swap_adapter(Some(a));
        }
        self.loaded = id;
        Ok(true)
    }

    /// Re-runs one chunk of `ep`; the replayed sample, or why it cannot be.
    pub fn replay_chunk(&mut self, ep: &Episode, c: &ChunkRecord) -> Result<Sample, String> {
        if c.x0.len() != H_PRED || c.a_base.len() != H_PRED {
            return Err("not H rows".into());
        }
        if !self
            .use_adapter(c.adapter_id)
            .map_err(|e| format!("{e:#}"))?
        {
            return Err(format!("adapter {:016x} not given", c.adapter_id));
        }
        let frames = history(ep, c).ok_or("no observation history")?;
        let m = self.runner.dims().points_per_frame;
        let mut obs = Observation::zeros(m);
        for (k, f) in frames.iter().enumerate().take(K_OBS) {
            obs.points[k * m..(k + 1) * m].copy_from_slice(&farthest_point_sample(&f.points, m));
            obs.proprio[k] = f.proprio;
            obs.stamps_ns[k] = f.stamp_ns;
        }
        let mut x0: ChunkMatrix = [[0.0; 10]; H_PRED];
        for (row, logged) in x0.iter_mut().zip(&c.x0) {
            *row = *logged;
        }
        let guide = chunk_guide(c)?;
        let mut out = Sample::default();
        self.runner
            .sample_guided(&obs, &x0, GateMode::Auto, guide.as_ref(), &mut out)
            .map_err(|e| format!("{e:#}"))?;
        Ok(out)
    }

    /// Re-runs every chunk of `ep` (named `name` in the report) and adds what it found to
    /// `report`: actions off by more than `tolerance`, gate decisions that differ, chunks that
    /// could not be re-run.
    pub fn check_episode(
        &mut self,
        name: &str,
        ep: &Episode,
        tolerance: f32,
        report: &mut ReplayReport,
    ) {
        for c in &ep.chunks {
            let at = format!("{name} chunk {}", c.seq);
            let out = match self.replay_chunk(ep, c) {
                Ok(out) => out,
                Err(why) => {
                    report.unchecked.push(format!("{at}: {why}"));
                    continue;
                }
            };
            report.checked += 1;
            let d = out
                .actions
                .iter()
                .zip(&c.a_base)
                .map(|(a, b)| decoded_distance(a, b))
                .fold(0.0f32, f32::max);
            if d > tolerance {
                report.violations.push((at.clone(), d));
            }
            if d > report.worst_action || report.worst_at.is_empty() {
                report.worst_action = report.worst_action.max(d);
                report.worst_at = at.clone();
            }
            if c.adapter_id != 0 {
                report.adapted += 1;
                report.worst_alpha = report.worst_alpha.max((out.alpha - c.gate_alpha).abs());
                if out.gate_open != c.gate_open {
                    report.gate_mismatches.push(at);
                }
            }
        }
    }
}

/// The largest entry of |decode(a) − decode(b)|: both rows as the robot receives them (rt-loop
/// records the chunk it decoded from the wire, whose 6D rotation is re-orthonormalised;
/// inference records the policy's raw rows). A row that does not decode counts as infinitely
/// far.
fn decoded_distance(a: &[f32; 10], b: &[f32; 10]) -> f32 {
    let decode = |v: &[f32; 10]| Action::from_policy(v).map(|x| x.to_policy());
    match (decode(a), decode(b)) {
        (Some(a), Some(b)) => a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max),
        _ => f32::INFINITY,
    }
}

/// Replays every chunk of every episode under `data` (see the module docs); chunks off by
/// more than `tolerance` are listed.
pub fn replay_folder(
    replayer: &mut Replayer,
    data: &Path,
    tolerance: f32,
) -> anyhow::Result<ReplayReport> {
    let mut report = ReplayReport::default();
    for path in list_episodes(data)? {
        let ep = match Episode::read(&path) {
            Ok(ep) => ep,
            Err(e) => {
                report.unchecked.push(format!("{}: {e}", path.display()));
                continue;
            }
        };
        replayer.check_episode(&path.display().to_string(), &ep, tolerance, &mut report);
    }
    Ok(report)
}
