//! Benchmark of one action chunk (encoder + N = 4 trunk/head Euler steps) on one thread:
//! ONNX Runtime running the exported package vs the same computation in candle, in the same run,
//! next to the FLOP count divided by this core's measured peak.
//!
//! `cargo run --release -p bench --bin policy-bench -- [--package DIR] [--iters N]`
//! Without `--package`, a model of the default configuration with random weights is used.

use candle_core::{Device, Tensor};
use ort::value::Tensor as OrtTensor;
use shm_types::stats::nearest_rank;
use std::time::Instant;
use trainer::export::{export_graphs, load_policy_model};
use trainer::policy::flops::chunk_flops;
use trainer::policy::{PolicyConfig, PolicyModel};

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let p = |q: f64| nearest_rank(&v, q).unwrap_or(f64::NAN);
    (p(0.5), p(0.99))
}

/// Euler steps per chunk.
const STEPS: usize = 4;

/// The value after `name` on the command line, if given.
fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

/// The model of the package at `package`, or one of the default configuration with random
/// weights.
fn bench_model(package: Option<String>) -> anyhow::Result<PolicyModel> {
    Ok(match package {
        Some(dir) => load_policy_model(std::path::Path::new(&dir))?.0,
        None => {
            let m = PolicyModel::new(&PolicyConfig::default(), 1)?;
            // Give the zero-initialised layers weights, so no path is trivially zero.
            for (_, v) in m.named_vars() {
                let r = (Tensor::randn(0f32, 0.05, v.shape(), &Device::Cpu)? + v.as_tensor())?;
                v.set(&r)?;
            }
            m
        }
    })
}

/// The sizes and the fixed inputs of one chunk (batch 1).
struct ChunkInputs {
    /// Observation frames K.
    k: usize,
    /// Points per frame M.
    mp: usize,
    /// Horizon H.
    h: usize,
    /// Action size A.
    a: usize,
    /// Condition tokens T.
    tn: usize,
    /// Condition token size D_c.
    dc: usize,
    /// Trunk width d.
    d: usize,
    /// Points `[1, K, M, 3]`.
    points: Vec<f32>,
    /// Proprio `[1, K, 10]`.
    proprio: Vec<f32>,
    /// ODE start `[1, H, A]`.
    x0: Vec<f32>,
}

impl ChunkInputs {
    /// Deterministic inputs for a model of `cfg`.
    fn new(cfg: &PolicyConfig) -> Self {
        let (k, mp, h, a) = (
            PolicyConfig::OBS_FRAMES,
            cfg.points_per_frame,
            PolicyConfig::HORIZON,
            PolicyConfig::ACTION_DIM,
        );
        Self {
            k,
            mp,
            h,
            a,
            tn: cfg.cond_tokens(),
            dc: cfg.cond_dim(),
            d: cfg.hidden_dim,
            points: (0..k * mp * 3)
                .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
                .collect(),
            proprio: (0..k * 10).map(|i| (i as f32 / 10.0) - 1.0).collect(),
            x0: (0..h * a)
                .map(|i| ((i * 13 % 29) as f32 / 14.0) - 1.0)
                .collect(),
        }
    }
}

/// The exported graphs in ONNX Runtime sessions, one thread each.
struct OrtChunk {
    /// `encoder.onnx`.
    enc: ort::session::Session,
    /// `trunk.onnx`.
    trunk: ort::session::Session,
    /// `head.onnx`.
    head: ort::session::Session,
}

impl OrtChunk {
    /// Sessions of `model`'s exported graphs.
    fn new(model: &PolicyModel) -> anyhow::Result<Self> {
        let g = export_graphs(model)?;
        Ok(Self {
            enc: policy::runtime::session_from_memory(&g.encoder, 1)?,
            trunk: policy::runtime::session_from_memory(&g.trunk, 1)?,
            head: policy::runtime::session_from_memory(&g.head, 1)?,
        })
    }

    /// One chunk: the encoder, then [`STEPS`] trunk and head Euler steps.
    fn run(&mut self, i: &ChunkInputs) -> anyhow::Result<Vec<f32>> {
        let (k, mp, h, a) = (i.k, i.mp, i.h, i.a);
        let dt = 1.0 / STEPS as f32;
        let out = self.enc.run(ort::inputs![
            "points" => OrtTensor::from_array(([1, k, mp, 3], i.points.clone()))?,
            "proprio" => OrtTensor::from_array(([1, k, 10], i.proprio.clone()))?,
        ])?;
        let cond = out["cond"].try_extract_tensor::<f32>()?.1.to_vec();
        drop(out);
        let mut x = i.x0.clone();
        for n in 0..STEPS {
            let out = self.trunk.run(ort::inputs![
                "x" => OrtTensor::from_array(([1, h, a], x.clone()))?,
                "t" => OrtTensor::from_array(([1], vec![n as f32 * dt]))?,
                "dt" => OrtTensor::from_array(([1], vec![dt]))?,
                "cond" => OrtTensor::from_array(([1, i.tn, i.dc], cond.clone()))?,
            ])?;
            let hid = out["hidden"].try_extract_tensor::<f32>()?.1.to_vec();
            drop(out);
            let out = self
                .head
                .run(ort::inputs!["hidden" => OrtTensor::from_array(([1, h, i.d], hid))?])?;
            let v = out["velocity"].try_extract_tensor::<f32>()?.1;
            x.iter_mut().zip(v).for_each(|(x, v)| *x += dt * v);
        }
        Ok(x)
    }
}

/// The same chunk in candle.
fn candle_chunk(model: &PolicyModel, i: &ChunkInputs) -> anyhow::Result<Vec<f32>> {
    let dev = Device::Cpu;
    let cond = model.encode(
        &Tensor::from_vec(i.points.clone(), (1, i.k, i.mp, 3), &dev)?,
        &Tensor::from_vec(i.proprio.clone(), (1, i.k, 10), &dev)?,
    )?;
    let x = model.sample(
        &cond,
        &Tensor::from_vec(i.x0.clone(), (1, i.h, i.a), &dev)?,
        STEPS,
    )?;
    Ok(x.flatten_all()?.to_vec1()?)
}

/// Wall times of `iters` runs of `f`, ms, after a warm-up of a tenth as many (plus 3).
fn time_runs(
    iters: usize,
    f: &mut dyn FnMut() -> anyhow::Result<Vec<f32>>,
) -> anyhow::Result<Vec<f64>> {
    for _ in 0..iters / 10 + 3 {
        std::hint::black_box(f()?);
    }
    (0..iters)
        .map(|_| {
            let s = Instant::now();
            std::hint::black_box(f()?);
            Ok(s.elapsed().as_secs_f64() * 1e3)
        })
        .collect()
}

/// The measured figures of a run.
struct Figures {
    /// Timed runs per method.
    iters: usize,
    /// ONNX Runtime p50 and p99, ms.
    ort: (f64, f64),
    /// candle p50 and p99, ms.
    candle: (f64, f64),
    /// Largest difference between the two chunks.
    diff: f32,
}

/// Prints the report of `figures` for `model` next to the FLOP bound of this core.
fn print_report(model: &PolicyModel, figures: &Figures) {
    let cfg = &model.config;
    let Figures {
        iters,
        ort: (o50, o99),
        candle: (c50, c99),
        diff,
    } = *figures;
    let peak = bench::graphs::measured_peak();
    let flops = chunk_flops(cfg, STEPS);
    let bound_ms = flops as f64 / peak * 1e3;
    println!(
        "policy chunk benchmark: encoder + {STEPS} × (trunk + head), batch 1, one thread, {iters} runs"
    );
    println!(
        "  model: M={} points/frame, d={}, {} blocks, {} heads, {} parameters",
        cfg.points_per_frame,
        cfg.hidden_dim,
        cfg.blocks,
        cfg.heads,
        model.parameter_count()
    );
    println!("  chunk FLOPs: {:.2} MFLOP", flops as f64 / 1e6);
    println!(
        "  measured peak of this core: {:.1} GFLOP/s (f32 FMA in registers)",
        peak / 1e9
    );
    println!("  FLOPs / peak:         {bound_ms:8.3} ms");
    println!(
        "  ONNX Runtime:  p50 {o50:8.3} ms   p99 {o99:8.3} ms   ({:.1} % of peak at p50)",
        bound_ms / o50 * 100.0
    );
    println!(
        "  candle:        p50 {c50:8.3} ms   p99 {c99:8.3} ms   ({:.1} % of peak at p50)",
        bound_ms / c50 * 100.0
    );
    println!("  candle / ONNX Runtime at p50: {:.2}×", c50 / o50);
    println!("  max |ONNX Runtime − candle| over the chunk: {diff:.2e}");
}

fn main() -> anyhow::Result<()> {
    // candle reads its thread count from RAYON_NUM_THREADS: one thread, as ONNX Runtime gets.
    // SAFETY: called first thing in main, before any other thread exists.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    let args: Vec<String> = std::env::args().collect();
    let iters: usize = arg(&args, "--iters")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(300);
    let model = bench_model(arg(&args, "--package"))?;
    let inputs = ChunkInputs::new(&model.config);
    let mut ort_chunk = OrtChunk::new(&model)?;
    let a1 = ort_chunk.run(&inputs)?;
    let a2 = candle_chunk(&model, &inputs)?;
    let diff = a1
        .iter()
        .zip(&a2)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    let ort_times = time_runs(iters, &mut || ort_chunk.run(&inputs))?;
    let candle_times = time_runs(iters, &mut || candle_chunk(&model, &inputs))?;
    let figures = Figures {
        iters,
        ort: percentiles(ort_times),
        candle: percentiles(candle_times),
        diff,
    };
    print_report(&model, &figures);
    Ok(())
}
