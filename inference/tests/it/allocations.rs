//! Allocation count of the chunk path after warm-up, with a counting global allocator.
//!
//! The observation build, the x0 draw, the session runs on bound tensors, the Euler loop, the
//! chunk fill and the statistics allocate nothing. ONNX Runtime's own C++ allocations (its
//! arena) do not pass through Rust's allocator and are not counted here.

use crate::common::{adapted_runner, feed, policy_and_open_adapter};
use inference::observation::ObservationHistory;
use inference::server::{Server, fill_chunk};
use policy::adapter_check::probe_observation;
use policy::{Observation, PolicyRunner, Sample};
use shm_types::clock::SimClock;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::ChunkRequest;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator unchanged; only counts on the side.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    let r = f();
    ON.with(|o| o.set(false));
    (r, COUNT.with(Cell::get))
}

#[test]
fn chunk_path_allocates_nothing_after_warm_up() {
    let tmp = tempfile::Builder::new()
        .prefix("fc-inference-alloc-")
        .tempdir()
        .unwrap();
    let root = tmp.path();
    policy_and_open_adapter(root);
    let (pkg, runner) = adapted_runner(root);
    let runs_per_chunk = 2 + 2 * runner.ode_steps() as u64;
    let mut server = Server::new(runner, 3);
    // Seam guidance on: every chunk after the first is pinned to the one before it.
    server.set_seam(inference::seam::SeamConfig {
        enabled: true,
        decay_rows: 2,
    });
    let obs = probe_observation(&pkg);
    let clock = SimClock::new(1);
    let mut chunk = ActionChunk::default();
    let mut t = 1_000_000_000u64;
    let mut per_chunk = Vec::new();
    for i in 0..25 {
        feed(server.history_mut(), &obs, 500, t);
        let req = ChunkRequest {
            header: Header::new(i + 1, t),
            request_seq: i + 1,
            start_stamp_ns: t + 200_000_000,
            ..Default::default()
        };
        let (r, n) = counted(|| server.handle_request(&req, &clock, &mut chunk));
        r.unwrap();
        assert!(chunk.gate_open == 1 && chunk.is_finite());
        assert_eq!(
            chunk.guide_weights.iter().any(|w| *w > 0.0),
            i > 0,
            "chunk {i}"
        );
        if i >= 5 {
            per_chunk.push(n);
        }
        t += 100_000_000;
    }
    println!(
        "allocations per chunk after warm-up: {per_chunk:?} ({runs_per_chunk} session runs per chunk)"
    );
    assert!(
        per_chunk.iter().all(|&n| n == per_chunk[0]),
        "allocation count must not vary or grow: {per_chunk:?}"
    );
    assert_eq!(
        per_chunk[0], 0,
        "{} allocations for {runs_per_chunk} session runs",
        per_chunk[0]
    );

    // Our own parts of the chunk path allocate nothing at all.
    let mut hist = ObservationHistory::new();
    feed(&mut hist, &obs, 500, t);
    feed(&mut hist, &obs, 500, t + 100_000_000);
    let mut o = Observation::zeros(pkg.manifest.dims.points_per_frame);
    let mut s = Sample::default();
    hist.build(u64::MAX, &mut o).unwrap();
    let (r, n) = counted(|| hist.build(u64::MAX, &mut o));
    r.unwrap();
    assert_eq!(n, 0, "observation build allocated");
    let mut r2 = PolicyRunner::new(&pkg, 1).unwrap();
    r2.sample(&o, &policy::adapter_check::probe_x0(), &mut s)
        .unwrap();
    let (r, n) = counted(|| fill_chunk(&s, &policy::adapter_check::probe_x0(), 1, &mut chunk));
    r.unwrap();
    assert_eq!(n, 0, "chunk fill allocated");
}
