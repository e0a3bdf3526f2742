//! FlowCorrect vs the retrain baseline on the same corrections (the paper's Table III): wall
//! time and peak memory of each, each run in its own child process so their peaks are their
//! own, and the number of trainable parameters.
//!
//! `bench-fc-vs-rt [--data DIR --base PKG] [--cases 4 --corrections 10 --anchors 5]
//! [--config trainer.toml] [--fc-epochs N] [--rt-epochs N] [--threads N] [--trunk-batch N]`
//!
//! Memory is given three ways: the peak resident set (`VmHWM`), the same above what the
//! process held before the method began (the binary and ONNX Runtime's library), and the peak
//! of anonymous memory above its start (heap and stacks, sampled every 2 ms: what the method
//! itself allocates, without the code pages of the libraries it runs).
//!
//! Without `--data`/`--base` it first writes a base policy package of the default size
//! (untrained weights: the cost of training does not depend on them) and, per case, a corrected
//! rollout with `--corrections` corrected chunks and a successful rollout with `--anchors`
//! chunks, each case in its own scene.

use clap::Parser;
use shm_types::action::Action;
use shm_types::dims::{ACTION_PERIOD_NS, H_EXEC, H_PRED};
use shm_types::episode::{
    ChunkRecord, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use shm_types::normalization::Normalizer;
use shm_types::offset::Offset;
use shm_types::pose::Pose;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use trainer::dataset::Normalization;
use trainer::dataset::corrections::{Selection, load_corrections};
use trainer::flowcorrect::command::correct;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::retrain::{
    DEFAULT_RETRAIN_EPOCHS, DEFAULT_RETRAIN_LR, RetrainArgs, retrain, retrain_samples,
};

#[derive(Debug, Parser)]
struct Args {
    /// Folder of corrected and successful rollouts (generated when absent).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Base policy package (a default-size one is written when absent).
    #[arg(long)]
    base: Option<PathBuf>,
    /// Generated data: cases (scenes).
    #[arg(long, default_value_t = 4)]
    cases: u64,
    /// Generated data: corrected chunks per case.
    #[arg(long, default_value_t = 10)]
    corrections: u64,
    /// Generated data: anchor chunks per case.
    #[arg(long, default_value_t = 5)]
    anchors: u64,
    /// FlowCorrect stage 1 epochs (`trainer correct`'s default when absent).
    #[arg(long, default_value_t = FlowCorrectConfig::default().flow_edit.epochs)]
    fc_epochs: usize,
    /// FlowCorrect stage 2 epochs (`trainer correct`'s default when absent).
    #[arg(long, default_value_t = FlowCorrectConfig::default().gate.epochs)]
    gate_epochs: usize,
    /// Retrain epochs (`trainer retrain`'s default when absent).
    #[arg(long, default_value_t = DEFAULT_RETRAIN_EPOCHS)]
    rt_epochs: usize,
    /// ONNX Runtime threads for FlowCorrect's trunk (faer and RT's candle use every core by
    /// default; 2 gives both methods the whole 2-core machine).
    #[arg(long, default_value_t = FlowCorrectConfig::default().threads)]
    threads: usize,
    /// Samples per trunk call in FlowCorrect (its working memory is set by this; 0 sizes it
    /// from the policy, as `trainer correct` does).
    #[arg(long, default_value_t = FlowCorrectConfig::default().trunk_batch)]
    trunk_batch: usize,
    /// Generated data: a trainer configuration file whose `[policy]` section sizes the base
    /// policy (the default size when absent).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run one method in this process and print its figures (used by the parent).
    #[arg(long)]
    only: Option<String>,
}

/// A memory figure of this process from `/proc/self/status`, kB (`VmHWM` peak, `VmRSS` now).
fn status_kb(key: &str) -> u64 {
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

fn action(k: u64, case: u64) -> [f32; 10] {
    let pose = Pose::new(
        nalgebra::Vector3::new(0.4 + 0.005 * k as f64, 0.1 * case as f64 - 0.15, 0.3),
        nalgebra::UnitQuaternion::identity(),
    );
    Action::new(pose, 1.0).to_policy()
}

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

fn write_episode(path: &Path, case: u64, chunks: u64, corrected: bool) -> anyhow::Result<()> {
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
        let a_base: Vec<[f32; 10]> = (0..H_PRED as u64)
            .map(|k| action(c * H_EXEC as u64 + k, case))
            .collect();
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
fn generate(a: &Args, root: &Path) -> anyhow::Result<(PathBuf, PathBuf)> {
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
    for case in 0..a.cases {
        write_episode(
            &data.join(format!("case{case}-corrected.mcap")),
            case,
            a.corrections,
            true,
        )?;
        write_episode(
            &data.join(format!("case{case}-anchor.mcap")),
            case,
            a.anchors,
            false,
        )?;
    }
    Ok((data, base))
}

fn run_one(data: &Path, base: &Path, a: &Args, method: &str) -> anyhow::Result<()> {
    policy::runtime::init()?;
    // What the process holds before either method starts: the binary and ONNX Runtime's
    // library, the same for both.
    let base_rss = status_kb("VmRSS:");
    let base_anon = status_kb("RssAnon:");
    let sampler = AnonPeak::start();
    let start = Instant::now();
    let (params, corrections, anchors) = match method {
        "fc" => {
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
        "rt" => {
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
        other => anyhow::bail!("unknown method {other:?} (fc or rt)"),
    };
    let peak_anon = sampler.stop();
    println!(
        "RESULT {method} wall_s={:.3} peak_rss_kb={} base_rss_kb={base_rss} peak_anon_kb={peak_anon} base_anon_kb={base_anon} params={params} corrections={corrections} anchors={anchors}",
        start.elapsed().as_secs_f64(),
        status_kb("VmHWM:"),
    );
    Ok(())
}

fn field(line: &str, key: &str) -> f64 {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key)?.strip_prefix('=')?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Runs `method` (`fc` or `rt`) in a child process of this binary on `data` and `base`;
/// returns its RESULT line.
fn run_child(a: &Args, data: &Path, base: &Path, method: &str) -> anyhow::Result<String> {
    let out = Command::new(std::env::current_exe()?)
        .arg("--data")
        .arg(data)
        .arg("--base")
        .arg(base)
        .args(["--fc-epochs", &a.fc_epochs.to_string()])
        .args(["--gate-epochs", &a.gate_epochs.to_string()])
        .args(["--rt-epochs", &a.rt_epochs.to_string()])
        .args(["--threads", &a.threads.to_string()])
        .args(["--trunk-batch", &a.trunk_batch.to_string()])
        .args(["--only", method])
        .output()?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    anyhow::ensure!(
        out.status.success(),
        "{method} run failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = text
        .lines()
        .find(|l| l.starts_with("RESULT"))
        .ok_or_else(|| anyhow::anyhow!("{method}: no RESULT line"))?
        .to_owned();
    Ok(line)
}

/// Prints the comparison of the RESULT lines of FlowCorrect (`fc`) and the retrain
/// baseline (`rt`).
fn print_comparison(fc: &str, rt: &str) {
    let (tf, tr) = (field(fc, "wall_s"), field(rt, "wall_s"));
    let (mf, mr) = (field(fc, "peak_rss_kb"), field(rt, "peak_rss_kb"));
    let (bf, br) = (field(fc, "base_rss_kb"), field(rt, "base_rss_kb"));
    let (af, ar) = (field(fc, "peak_anon_kb"), field(rt, "peak_anon_kb"));
    let (abf, abr) = (field(fc, "base_anon_kb"), field(rt, "base_anon_kb"));
    println!(
        "data: {} corrections, {} anchors",
        field(fc, "corrections"),
        field(fc, "anchors")
    );
    println!(
        "method  wall_s   peak_rss_MiB  above_start_MiB  heap_above_start_MiB  trainable_params"
    );
    for (name, t, m, b, an, ab, r) in [
        ("FC", tf, mf, bf, af, abf, fc),
        ("RT", tr, mr, br, ar, abr, rt),
    ] {
        println!(
            "{name}      {t:7.2}  {:12.1}  {:15.1}  {:20.1}  {}",
            m / 1024.0,
            (m - b) / 1024.0,
            (an - ab) / 1024.0,
            field(r, "params")
        );
    }
    println!(
        "FC/RT   time {:.3}  memory {:.3}  above the start {:.3}  heap above the start {:.3}",
        tf / tr,
        mf / mr,
        (mf - bf) / (mr - br),
        (af - abf) / (ar - abr)
    );
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    // Generated data lives in a folder removed when main returns (on an error too).
    let mut scratch = None;
    let (data, base) = match (&a.data, &a.base, &a.only) {
        (Some(d), Some(b), _) => (d.clone(), b.clone()),
        (None, None, None) => {
            let dir = tempfile::Builder::new()
                .prefix("bench-fc-vs-rt-")
                .tempdir()?;
            let paths = generate(&a, dir.path())?;
            scratch = Some(dir);
            paths
        }
        _ => anyhow::bail!("give both --data and --base, or neither"),
    };
    if let Some(m) = &a.only {
        return run_one(&data, &base, &a, m);
    }
    let mut results = Vec::new();
    for method in ["fc", "rt"] {
        let line = run_child(&a, &data, &base, method)?;
        println!("{line}");
        results.push(line);
    }
    drop(scratch);
    print_comparison(&results[0], &results[1]);
    Ok(())
}
