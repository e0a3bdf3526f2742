//! Benchmark of the inference process's hot paths, every figure against a baseline measured in
//! the same run:
//! - chunk latency p50/p99, base policy vs base + adapter (gate open), the adapter's overhead;
//! - chunk delivery latency over iceoryx2 vs a Unix-socket pair (one way, half the round trip);
//! - time from an adapter announcement to the first chunk that uses it, chunks streaming.
//!
//! Chunk latency uses a real policy package and adapter package when given (`--policy`,
//! `--adapter`), otherwise fixture packages of the design brief's starting size (M = 64,
//! D_c = 64, d = 96, a trunk of 3 cross-attention + MLP blocks); delivery and swap times always
//! use the fixture. `--json` prints every figure as one JSON object on stdout (for scripts such
//! as `tools/peers/pytorch`), the readable lines on stderr.

use clap::Parser;
use inference::loader::{LoadJob, Loader, LoaderConfig, LoaderEvent};
use inference::server::Server;
use inference::status::quantile;
use policy::adapter_check::probe_observation;
use policy::fixture::{FixtureSize, adapter_parts, write_policy};
use policy::package::{AdapterPackage, PolicyPackage};
use policy::runner::GateMode;
use policy::{Adapter, PolicyRunner};
use shm_types::camera_to_inference::PointCloud;
use shm_types::clock::MonotonicClock;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    about = "Chunk latency (base vs adapter), iceoryx2 vs Unix-socket delivery, adapter swap time."
)]
struct Args {
    /// Chunks timed per configuration.
    #[arg(long, default_value_t = 300)]
    chunks: usize,
    /// Round trips timed per transport.
    #[arg(long, default_value_t = 5000)]
    round_trips: usize,
    /// Adapter swaps timed.
    #[arg(long, default_value_t = 5)]
    swaps: usize,
    /// Intra-op threads per session.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Policy package to time (default: a fixture package).
    #[arg(long)]
    policy: Option<std::path::PathBuf>,
    /// Adapter package for `--policy` (default: a fixture adapter when no policy is given).
    #[arg(long, requires = "policy")]
    adapter: Option<std::path::PathBuf>,
    /// Print every figure as one JSON object on stdout (the readable lines go to stderr).
    #[arg(long)]
    json: bool,
}

/// Set by `--json`: stdout then holds only the JSON object.
static JSON: AtomicBool = AtomicBool::new(false);

/// `println!`, or `eprintln!` under `--json`.
macro_rules! out {
    ($($arg:tt)*) => {
        if JSON.load(Ordering::Relaxed) { eprintln!($($arg)*) } else { println!($($arg)*) }
    };
}

fn percentiles(mut v: Vec<u32>) -> (u32, u32) {
    v.sort_unstable();
    (quantile(&v, 0.5), quantile(&v, 0.99))
}

/// Chunk latencies, µs, of the base runner and the adapted one, alternating chunk by chunk.
/// The adapted runner runs with the gate forced open (the merged head on every step, as where
/// a correction applies; the gate runs once per chunk).
fn chunk_latencies(
    base: &mut PolicyRunner,
    adapted: &mut PolicyRunner,
    pkg: &PolicyPackage,
    n: usize,
) -> anyhow::Result<(Vec<u32>, Vec<u32>)> {
    let (b, a) = bench::graphs::alternating_chunk_times(
        pkg,
        n,
        (base, GateMode::Auto),
        (adapted, GateMode::ForceOpen),
    )?;
    let us = |v: Vec<f64>| v.into_iter().map(|t| t as u32).collect();
    Ok((us(b), us(a)))
}

fn swap_times(
    root: &Path,
    pkg: &PolicyPackage,
    fx: &policy::fixture::PolicyFixture,
    threads: usize,
    swaps: usize,
) -> anyhow::Result<Vec<u32>> {
    let runner = PolicyRunner::new(pkg, threads)?;
    let mut server = Server::new(runner, 2);
    let loader = Loader::start(
        pkg.clone(),
        LoaderConfig {
            threads,
            max_probe_velocity: 50.0,
            watch: None,
            trust: inference::loader::AdapterTrust::default(),
        },
    )?;
    server.set_retire(loader.retire_sender());
    let obs = probe_observation(pkg);
    let clock = MonotonicClock;
    let mut chunk = ActionChunk::default();
    let mut out = Vec::new();
    let mut seq = 0u64;
    for s in 0..swaps {
        let dir = root.join(format!("swap-{s}"));
        let sha = adapter_parts(fx, 100 + s as u64, s as u32 + 1, 40.0).write(&dir)?;
        let id = policy::package::id_from_sha256_hex(&sha);
        let announced = Instant::now();
        loader.request(LoadJob {
            path: dir,
            sha256: Some(sha),
        });
        // Chunks stream every 10 ms (ten times the rate rt-loop asks for them).
        loop {
            let t = shm_types::clock::monotonic_now_ns();
            let mut cloud = PointCloud {
                header: Header::new(seq + 1, t),
                count: obs.points.len() as u32,
                ..PointCloud::default()
            };
            cloud.points[..obs.points.len()].copy_from_slice(&obs.points);
            server.history_mut().push_cloud(&cloud);
            server.history_mut().push_state(&RobotState {
                header: Header::new(seq + 1, t),
                tcp_pose: [0.5, 0.0, 0.3, 3.0, 0.0, 0.0],
                ..Default::default()
            });
            while let Some(ev) = loader.poll() {
                match ev {
                    LoaderEvent::Ready { adapter, .. } => server.install(*adapter),
                    LoaderEvent::Rejected { reason, .. } => {
                        anyhow::bail!("bench adapter rejected: {reason}")
                    }
                }
            }
            seq += 1;
            let req = ChunkRequest {
                header: Header::new(seq, t),
                request_seq: seq,
                start_stamp_ns: t,
                observation_stamp_ns: t,
                episode: 0,
            };
            server.handle_request(&req, &clock, &mut chunk)?;
            if chunk.adapter_id == id {
                out.push(announced.elapsed().as_micros() as u32);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    Ok(out)
}

/// Times and prints the chunk latency of the base policy and of the adapted one; returns the
/// p50 and p99 of each, µs (base p50, base p99, adapted p50, adapted p99).
fn report_chunks(
    pkg: &PolicyPackage,
    apkg: &AdapterPackage,
    threads: usize,
    chunks: usize,
) -> anyhow::Result<(u32, u32, u32, u32)> {
    let mut base = PolicyRunner::new(pkg, threads)?;
    let mut adapted = PolicyRunner::new(pkg, threads)?;
    adapted.swap_adapter(Some(Adapter::new(apkg, &pkg.manifest.dims, threads)?));
    let (lb, la) = chunk_latencies(&mut base, &mut adapted, pkg, chunks)?;
    let (b50, b99) = percentiles(lb);
    let (a50, a99) = percentiles(la);
    out!("chunk latency, base only:        p50 {b50} us  p99 {b99} us");
    out!(
        "chunk latency, base + adapter:   p50 {a50} us  p99 {a99} us (gate open: merged head every step, gate once)"
    );
    out!(
        "adapter overhead: p50 {:+} us = {:+.1} %  p99 {:+.1} %  (target: under 5 %)",
        a50 as i64 - b50 as i64,
        100.0 * (a50 as f64 / b50 as f64 - 1.0),
        100.0 * (a99 as f64 / b99 as f64 - 1.0)
    );
    Ok((b50, b99, a50, a99))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    JSON.store(args.json, Ordering::Relaxed);
    let tmp = tempfile::tempdir()?;
    let root = tmp.path();
    let fx = write_policy(&root.join("policy"), 1, FixtureSize::default())?;
    let fixture_pkg = PolicyPackage::load(&root.join("policy"))?;
    adapter_parts(&fx, 2, 1, 40.0).write(&root.join("adapter"))?;
    let (pkg, apkg, what) = match (&args.policy, &args.adapter) {
        (Some(p), a) => {
            let pkg = PolicyPackage::load(p)?;
            let apkg = match a {
                Some(a) => AdapterPackage::load(a)?,
                None => {
                    anyhow::bail!("--policy needs --adapter (an adapter package trained for it)")
                }
            };
            (pkg, apkg, "policy package")
        }
        (None, _) => (
            fixture_pkg.clone(),
            AdapterPackage::load(&root.join("adapter"))?,
            "policy fixture",
        ),
    };
    let d = pkg.manifest.dims;
    out!(
        "{what}: M={} T={} D_c={} d={} N={} threads={}",
        d.points_per_frame,
        d.cond_tokens,
        d.cond_dim,
        d.hidden_dim,
        pkg.manifest.ode_steps,
        args.threads
    );

    let (b50, b99, a50, a99) = report_chunks(&pkg, &apkg, args.threads, args.chunks)?;

    let (i50, i99) = percentiles(bench::delivery::iceoryx2_one_way_ns(args.round_trips)?);
    let (u50, u99) = percentiles(bench::delivery::unix_one_way_ns(args.round_trips)?);
    out!(
        "ActionChunk ({} B) one-way delivery, iceoryx2:    p50 {i50} ns  p99 {i99} ns",
        std::mem::size_of::<ActionChunk>()
    );
    out!("ActionChunk one-way delivery, Unix socket pair:  p50 {u50} ns  p99 {u99} ns");
    out!(
        "iceoryx2 / Unix socket: p50 {:.2}x  p99 {:.2}x",
        i50 as f64 / u50 as f64,
        i99 as f64 / u99 as f64
    );

    let swaps = swap_times(root, &fixture_pkg, &fx, args.threads, args.swaps)?;
    let (s50, _) = percentiles(swaps.clone());
    let s_max = swaps.iter().max().copied().unwrap_or(0);
    out!(
        "adapter announcement -> first chunk using it (validation incl. probe run, chunks every 10 ms): median {:.1} ms  max {:.1} ms over {} swaps",
        s50 as f64 / 1000.0,
        s_max as f64 / 1000.0,
        swaps.len()
    );
    if args.json {
        let figures = serde_json::json!({
            "source": what, "points_per_frame": d.points_per_frame,
            "cond_tokens": d.cond_tokens, "cond_dim": d.cond_dim, "hidden_dim": d.hidden_dim,
            "ode_steps": pkg.manifest.ode_steps, "threads": args.threads, "chunks": args.chunks,
            "base_p50_us": b50, "base_p99_us": b99, "adapter_p50_us": a50, "adapter_p99_us": a99,
            "iceoryx2_one_way_p50_ns": i50, "iceoryx2_one_way_p99_ns": i99,
            "unix_one_way_p50_ns": u50, "unix_one_way_p99_ns": u99,
            "swaps": swaps.len(), "swap_median_us": s50, "swap_max_us": s_max,
        });
        println!("{figures}");
    }
    Ok(())
}
