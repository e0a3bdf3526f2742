//! FlowCorrect against the retrain baseline on the same corrections (the paper's Table III):
//! the generated data, one method's run with its wall time, memory and trainable parameters,
//! and the figures as the one type a parent reads from a child's stdout (JSON).
//!
//! Memory is given three ways: the peak resident set (`VmHWM`), the same above what the
//! process held before the method began (the binary and ONNX Runtime's library), and the peak
//! of anonymous memory above its start (heap and stacks, sampled every 2 ms: what the method
//! itself allocates, without the code pages of the libraries it runs).

use shm_types::action::Action;
use shm_types::dims::{ACTION_PERIOD_NS, H_EXEC, H_PRED};
use shm_types::episode::{
    ChunkRecord, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use shm_types::normalization::Normalizer;
use shm_types::offset::Offset;
use shm_types::pose::Pose;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use trainer::dataset::Normalization;
use trainer::dataset::corrections::{Selection, load_corrections};
use trainer::flowcorrect::command::correct;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::retrain::{DEFAULT_RETRAIN_LR, RetrainArgs, retrain, retrain_samples};

/// Which method to train.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// FlowCorrect: the LoRA adapter and the gate.
    Fc,
    /// The retrain baseline: the whole policy on the demonstrations' loss.
    Rt,
}

impl Method {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Fc => "fc",
            Method::Rt => "rt",
        }
    }
}

/// The generated data set.
#[derive(Clone, Debug)]
pub struct GenerateOptions {
    /// Cases (scenes).
    pub cases: u64,
    /// Corrected chunks per case.
    pub corrections: u64,
    /// Anchor chunks per case.
    pub anchors: u64,
    /// A trainer configuration file whose `[policy]` section sizes the base policy (the
    /// default size when absent).
    pub config: Option<PathBuf>,
}

/// The training budget of both methods.
#[derive(Clone, Copy, Debug)]
pub struct MethodOptions {
    /// FlowCorrect stage 1 epochs.
    pub fc_epochs: usize,
    /// FlowCorrect stage 2 (gate) epochs.
    pub gate_epochs: usize,
    /// Retrain epochs.
    pub rt_epochs: usize,
    /// ONNX Runtime threads for FlowCorrect's trunk.
    pub threads: usize,
    /// Samples per trunk call in FlowCorrect (0: sized from the policy).
    pub trunk_batch: usize,
}

impl Default for MethodOptions {
    fn default() -> Self {
        let fc = FlowCorrectConfig::default();
        Self {
            fc_epochs: fc.flow_edit.epochs,
            gate_epochs: fc.gate.epochs,
            rt_epochs: trainer::retrain::DEFAULT_RETRAIN_EPOCHS,
            threads: fc.threads,
            trunk_batch: fc.trunk_batch,
        }
    }
}

/// What one method's run measured.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MethodFigures {
    /// The method.
    pub method: Method,
    /// Wall time of the training, s.
    pub wall_s: f64,
    /// Peak resident set of the process (`VmHWM`), kB.
    pub peak_rss_kb: u64,
    /// Resident set before the method began, kB.
    pub base_rss_kb: u64,
    /// Peak anonymous memory during the method, kB.
    pub peak_anon_kb: u64,
    /// Anonymous memory before the method began, kB.
    pub base_anon_kb: u64,
    /// Trainable parameters.
    pub params: usize,
    /// Corrected samples trained on.
    pub corrections: usize,
    /// Anchor samples trained on.
    pub anchors: usize,
}

/// A memory figure of this process from `/proc/self/status`, kB (`VmHWM` peak, `VmRSS` now).
pub fn status_kb(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

/// The peak of `RssAnon` (heap and stacks: what a method allocates, without the pages of
/// mapped libraries), sampled every 2 ms by a thread of its own.
struct AnonPeak {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<u64>,
}

impl AnonPeak {
    fn start() -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("rss-sampler".into())
            .spawn(move || {
                let mut peak = 0;
                while !flag.load(Ordering::Relaxed) {
                    peak = peak.max(status_kb("RssAnon:"));
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
                peak.max(status_kb("RssAnon:"))
            })
            .expect("spawn rss-sampler thread");
        Self { stop, thread }
    }

    fn stop(self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap_or(0)
    }
}

/// A policy row as rt-loop receives and records it: decoded into a pose (the 6D rotation
/// re-orthonormalised) and encoded again.
fn decoded(row: &[f32; 10]) -> [f32; 10] {
    Action::from_policy(row).map_or(*row, |a| a.to_policy())
}

/// The pose action of step `k` of case `case`.
fn action(k: u64, case: u64) -> [f32; 10] {
    let pose = Pose::new(
        nalgebra::Vector3::new(0.4 + 0.005 * k as f64, 0.1 * case as f64 - 0.15, 0.3),
        nalgebra::UnitQuaternion::identity(),
    );
    Action::new(pose, 1.0).to_policy()
}

/// A point cloud of case `case`, varying with `c`.
fn cloud(case: u64, c: u64) -> Vec<[f32; 3]> {
    let centre = [0.3 * case as f32 - 0.45, 0.2, 0.1 + 0.05 * case as f32];
    (0..512u64)
        .map(|i| {
            let u = ((i * 37 + c * 11) % 512) as f32 / 512.0 - 0.5;
            let v = ((i * 13 + c) % 512) as f32 / 512.0 - 0.5;
            [
                centre[0] + 0.3 * u,
                centre[1] + 0.3 * v,
                centre[2] + 0.1 * u * v,
            ]
        })
        .collect()
}

/// Writes one rollout of `chunks` chunks for `case`, corrected (every step nudged) or not.
/// Each chunk's `a_base` is `bases[chunk]` when given (the base policy's own output, as the
/// trainer's replay check demands), otherwise a placeholder path.
fn write_episode(
    path: &Path,
    case: u64,
    chunks: u64,
    corrected: bool,
    bases: Option<&[Vec<[f32; 10]>]>,
) -> anyhow::Result<()> {
    let kind = if corrected {
        EpisodeKind::CorrectedRollout
    } else {
        EpisodeKind::Rollout
    };
    let meta = EpisodeMeta {
        task: "pick-place".into(),
        seed: case,
        kind,
        outcome: None,
        policy_id: 1,
        adapter_id: 0,
        config_hash: String::new(),
        labels: vec![format!("case-{case}")],
    };
    let offset = [0.02, -0.01 * case as f64, 0.01, 0.0, 0.0, 0.1];
    let b = Offset::from_vector(&nalgebra::Vector6::from_row_slice(&offset), None);
    let mut w = EpisodeWriter::create(path, &meta)?;
    let t0 = 1_000_000_000u64;
    for c in 0..chunks {
        let start = t0 + c * H_EXEC as u64 * ACTION_PERIOD_NS;
        for back in [2, 1] {
            w.observation(&ObservationRecord {
                stamp_ns: start - back * ACTION_PERIOD_NS,
                points: cloud(case, 2 * c + back),
                proprio: action(c * H_EXEC as u64, case),
            })?;
        }
        let a_base: Vec<[f32; 10]> = match bases {
            Some(b) => b[c as usize].clone(),
            None => (0..H_PRED as u64)
                .map(|k| action(c * H_EXEC as u64 + k, case))
                .collect(),
        };
        let x0 = (0..H_PRED)
            .map(|k| {
                std::array::from_fn(|j| (((k * 7 + j * 3 + c as usize) % 11) as f32 - 5.0) / 5.0)
            })
            .collect();
        w.chunk(&ChunkRecord {
            seq: c,
            start_stamp_ns: start,
            first_index: 0,
            observation_stamp_ns: start - ACTION_PERIOD_NS,
            x0,
            a_base: a_base.clone(),
            gate_alpha: 0.0,
            gate_open: false,
            policy_id: 1,
            adapter_id: 0,
            guide: Vec::new(),
            guide_weights: Vec::new(),
        })?;
        for (i, base) in a_base.iter().enumerate().take(H_EXEC) {
            let a_corr = if corrected {
                b.apply(&Action::from_policy(base).expect("valid action"))
                    .to_policy()
            } else {
                *base
            };
            w.step(&StepRecord {
                stamp_ns: start + i as u64 * ACTION_PERIOD_NS + 1_000,
                executed: a_corr,
                a_base: Some(*base),
                offset: corrected.then_some(offset),
                offset_gripper: None,
                a_corr: Some(a_corr),
                mask: corrected,
                chunk_seq: c,
                index_in_chunk: i as u32,
                measured: None,
                control: None,
            })?;
        }
    }
    w.finish(Outcome::Success)?;
    Ok(())
}

/// Writes the base package and episodes into `root`; returns (data, base).
pub fn generate(a: &GenerateOptions, root: &Path) -> anyhow::Result<(PathBuf, PathBuf)> {
    let (data, base) = (root.join("episodes"), root.join("base"));
    std::fs::create_dir_all(&data)?;
    let norm = Normalization {
        action: Normalizer::new([-1.5; 10], [1.5; 10]).expect("bounds"),
        proprio: Normalizer::new([-1.5; 10], [1.5; 10]).expect("bounds"),
        point: Normalizer::new([-1.0, -1.0, -0.2], [1.0, 1.0, 0.6]).expect("bounds"),
    };
    let sizes = match &a.config {
        Some(path) => trainer::policy::TrainerConfig::load(path)?.policy,
        None => trainer::policy::PolicyConfig::default(),
    };
    let model = trainer::policy::PolicyModel::new(&sizes, 1)?;
    trainer::export::write_policy_package(&base, "pick-place", &model, &norm, toml::Table::new())?;
    let mut replayer = trainer::replay::Replayer::new(&base, &[], 1)?;
    for case in 0..a.cases {
        for (name, chunks, corrected) in [
            ("corrected", a.corrections, true),
            ("anchor", a.anchors, false),
        ] {
            let path = data.join(format!("case{case}-{name}.mcap"));
            // First with placeholder actions, then with what the base policy makes of each
            // chunk's observations and x0, decoded as rt-loop records it (the observations do
            // not depend on the actions).
            write_episode(&path, case, chunks, corrected, None)?;
            let ep = shm_types::episode::Episode::read(&path)?;
            let bases = ep
                .chunks
                .iter()
                .map(|c| {
                    replayer
                        .replay_chunk(&ep, c)
                        .map(|s| s.actions.iter().map(decoded).collect())
                        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            write_episode(&path, case, chunks, corrected, Some(&bases))?;
        }
    }
    Ok((data, base))
}

/// Runs `method` in this process on `data` and `base` and returns its figures. The memory
/// figures are this process's: run each method in a process of its own to compare them.
pub fn run_method(
    data: &Path,
    base: &Path,
    a: &MethodOptions,
    method: Method,
) -> anyhow::Result<MethodFigures> {
    policy::runtime::init()?;
    // What the process holds before either method starts: the binary and ONNX Runtime's
    // library, the same for both.
    let base_rss = status_kb("VmRSS:");
    let base_anon = status_kb("RssAnon:");
    let sampler = AnonPeak::start();
    let start = Instant::now();
    let (params, corrections, anchors) = match method {
        Method::Fc => {
            // The adapter package is written into a folder removed when the run ends.
            let scratch = tempfile::Builder::new()
                .prefix("bench-fc-adapter-")
                .tempdir()?;
            let mut cfg = FlowCorrectConfig::new(data, base, &scratch.path().join("adapter"));
            cfg.flow_edit.epochs = a.fc_epochs;
            cfg.gate.epochs = a.gate_epochs;
            cfg.threads = a.threads;
            cfg.trunk_batch = a.trunk_batch;
            let s = correct(&cfg)?;
            (s.adapter.parameter_count(), s.counts.0, s.counts.1)
        }
        Method::Rt => {
            let set = load_corrections(data, &Selection::default())?;
            let samples = retrain_samples(&set, true);
            let args = RetrainArgs {
                data: data.into(),
                base: base.into(),
                out: PathBuf::new(),
                task: vec![],
                max_anchors: None,
                no_anchors: false,
                epochs: a.rt_epochs,
                lr: DEFAULT_RETRAIN_LR,
                seed: 0,
            };
            let (t, _, _) = retrain(base, &samples, &args.train_config(), &mut |_| {})?;
            (
                t.model.parameter_count(),
                set.corrections.len(),
                set.anchors.len(),
            )
        }
    };
    let peak_anon_kb = sampler.stop();
    Ok(MethodFigures {
        method,
        wall_s: start.elapsed().as_secs_f64(),
        peak_rss_kb: status_kb("VmHWM:"),
        base_rss_kb: base_rss,
        peak_anon_kb,
        base_anon_kb: base_anon,
        params,
        corrections,
        anchors,
    })
}
