//! Chunk inference against its FLOP bound: this core's measured peak f32 throughput, and the
//! production runner (`policy::PolicyRunner`, as the inference process runs it) on a policy
//! package, one thread.

use policy::adapter_check::{probe_observation, probe_x0};
use policy::package::PolicyPackage;
use policy::runner::{GateMode, GraphForm};
use policy::{PolicyRunner, Sample};
use rand::SeedableRng;
use std::path::Path;
use std::time::Instant;
use trainer::policy::flops::{chunk_flops, split_chunk_flops};

/// A policy's chunk, timed, beside the FLOP bound of this core.
#[derive(Clone, Copy, Debug)]
pub struct ChunkFigures {
    /// Chunks timed.
    pub chunks: usize,
    /// Median and 99th percentile of one chunk, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// The same with the package's graphs as written (the whole trunk at every step, nothing
    /// fused), the baseline, interleaved chunk by chunk.
    pub whole_p50_us: f64,
    /// FLOPs of one chunk (encoder and N trunk and head steps).
    pub flops: u64,
    /// FLOPs of one chunk as the runner computes it (the trunk's condition part once, its time
    /// part kept from chunk to chunk).
    pub split_flops: u64,
    /// This core's measured peak, FLOP/s.
    pub peak_flops: f64,
}

impl ChunkFigures {
    /// The FLOPs over the peak: no implementation on this core can be faster, µs.
    pub fn bound_us(&self) -> f64 {
        self.flops as f64 / self.peak_flops * 1e6
    }

    /// The same bound for the FLOPs the split trunk leaves, µs.
    pub fn split_bound_us(&self) -> f64 {
        self.split_flops as f64 / self.peak_flops * 1e6
    }
}

/// Times `chunks` chunks of the package at `dir` in the production runner on one thread
/// (after 20 unmeasured ones; a fresh x0 each), alternating chunk by chunk with a runner of
/// the graphs as packaged (the whole trunk at every step, unfused), and measures this core's
/// peak.
pub fn chunk_vs_bound(dir: &Path, chunks: usize) -> anyhow::Result<ChunkFigures> {
    let (model, _, pkg) = trainer::export::load_policy_model(dir)?;
    let steps = pkg.manifest.ode_steps;
    let flops = chunk_flops(&model.config, steps);
    let split_flops = split_chunk_flops(&model.config, steps);
    drop(model);
    let (split, whole) = chunk_times(&pkg, chunks)?;
    let q = |v: &[f64], f: f64| shm_types::stats::nearest_rank(v, f).unwrap_or(f64::NAN);
    Ok(ChunkFigures {
        chunks,
        p50_us: q(&split, 0.5),
        p99_us: q(&split, 0.99),
        whole_p50_us: q(&whole, 0.5),
        flops,
        split_flops,
        peak_flops: measured_peak(),
    })
}

/// Sorted chunk times of the production runner and of the as-packaged one, µs.
fn chunk_times(pkg: &PolicyPackage, n: usize) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let mut split = PolicyRunner::new(pkg, 1)?;
    let mut whole = PolicyRunner::with_form(pkg, 1, GraphForm::AS_PACKAGED)?;
    let (mut a, mut b) = alternating_chunk_times(
        pkg,
        n,
        (&mut split, GateMode::Auto),
        (&mut whole, GateMode::Auto),
    )?;
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    Ok((a, b))
}

/// Chunk times, µs, of two runners on `pkg`'s probe observation, alternating chunk by chunk
/// (the same fresh x0 for both) so that drift on a shared machine hits both alike; 20
/// unmeasured rounds first, then `n`. Each runner samples with its gate mode.
pub fn alternating_chunk_times(
    pkg: &PolicyPackage,
    n: usize,
    (first, first_mode): (&mut PolicyRunner, GateMode),
    (second, second_mode): (&mut PolicyRunner, GateMode),
) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let obs = probe_observation(pkg);
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let mut x0 = probe_x0();
    let mut s = Sample::default();
    let (mut a, mut b) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n + 20 {
        inference::server::draw_x0(&mut rng, &mut x0);
        let t = Instant::now();
        first.sample_with(&obs, &x0, first_mode, &mut s)?;
        let ta = t.elapsed().as_secs_f64() * 1e6;
        let t = Instant::now();
        second.sample_with(&obs, &x0, second_mode, &mut s)?;
        let tb = t.elapsed().as_secs_f64() * 1e6;
        if i >= 20 {
            a.push(ta);
            b.push(tb);
        }
    }
    Ok((a, b))
}

/// Peak single-core f32 throughput, FLOP/s, of fused multiply-adds in registers: the best of
/// many short trials, so a trial the scheduler interrupted does not lower it.
pub fn measured_peak() -> f64 {
    (0..40).map(|_| measured_peak_once()).fold(0.0, f64::max)
}

fn measured_peak_once() -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA (checked just above).
        return unsafe { peak_avx2_fma() };
    }
    peak_portable()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn peak_avx2_fma() -> f64 {
    use std::arch::x86_64::*;
    const ACC: usize = 12;
    let iters = 500_000u64;
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1e-7);
    let mut acc = [_mm256_set1_ps(1.0); ACC];
    let start = Instant::now();
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let s = start.elapsed().as_secs_f64();
    let mut sum = _mm256_setzero_ps();
    for x in acc {
        sum = _mm256_add_ps(sum, x);
    }
    let mut out = [0f32; 8];
    // SAFETY: `out` holds 8 f32, the unaligned store writes exactly 8.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    std::hint::black_box(out);
    (iters * ACC as u64 * 8 * 2) as f64 / s
}

fn peak_portable() -> f64 {
    const ACC: usize = 32;
    let iters = 500_000u64;
    let mut acc = [1.0f32; ACC];
    let (a, b) = (
        std::hint::black_box(0.999_999f32),
        std::hint::black_box(1e-7f32),
    );
    let start = Instant::now();
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = *x * a + b;
        }
    }
    let s = start.elapsed().as_secs_f64();
    std::hint::black_box(acc);
    (iters * ACC as u64 * 2) as f64 / s
}
