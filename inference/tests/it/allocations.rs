//! Allocation count of the chunk path after warm-up, with a counting global allocator.
//!
//! The observation build, the x0 draw, the session runs on bound tensors, the Euler loop, the
//! chunk fill and the statistics allocate nothing. ONNX Runtime's own C++ allocations (its
//! arena) do not pass through Rust's allocator and are not counted here.

use inference::observation::ObservationHistory;
use inference::server::{Server, fill_chunk};
use policy::adapter_check::probe_observation;
use policy::fixture::{FixtureSize, adapter_parts, write_policy};
use policy::package::{AdapterPackage, PolicyPackage};
use policy::{Adapter, Observation, PolicyRunner, Sample};
use shm_types::camera_to_inference::PointCloud;
use shm_types::clock::SimClock;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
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

fn feed(h: &mut ObservationHistory, obs: &Observation, t_ns: u64) {
    let mut cloud = PointCloud {
        header: Header::new(1, t_ns),
        count: 500,
        ..PointCloud::default()
    };
    for (i, p) in cloud.points.iter_mut().take(500).enumerate() {
        *p = obs.points[i % obs.points.len()];
        p[2] += (i as f32) * 1e-4;
    }
    let state = RobotState {
        header: Header::new(1, t_ns),
        tcp_pose: [0.5, 0.0, 0.3, 3.0, 0.1, 0.0],
        gripper: 0.5,
        ..RobotState::default()
    };
    h.push_state(&state);
    h.push_cloud(&cloud);
}

#[test]
fn chunk_path_allocates_nothing_after_warm_up() {
    let tmp = tempfile::Builder::new()
        .prefix("fc-inference-alloc-")
        .tempdir()
        .unwrap();
    let root = tmp.path();
    let size = FixtureSize {
        points_per_frame: 32,
        cond_dim: 32,
        hidden_dim: 48,
        trunk_blocks: 1,
    };
    let fx = write_policy(&root.join("policy"), 1, size).unwrap();
    let pkg = PolicyPackage::load(&root.join("policy")).unwrap();
    adapter_parts(&fx, 2, 1, 40.0)
        .write(&root.join("adapter"))
        .unwrap();
    let adapter = Adapter::new(
        &AdapterPackage::load(&root.join("adapter")).unwrap(),
        &pkg.manifest.dims,
        1,
    )
    .unwrap();
    let mut runner = PolicyRunner::new(&pkg, 1).unwrap();
    runner.swap_adapter(Some(adapter));
    let runs_per_chunk = 2 + 2 * runner.ode_steps() as u64;
    let mut server = Server::new(runner, 3);
    let obs = probe_observation(&pkg);
    let clock = SimClock::new(1);
    let mut chunk = ActionChunk::default();
    let mut t = 1_000_000_000u64;
    let mut per_chunk = Vec::new();
    for i in 0..25 {
        feed(server.history_mut(), &obs, t);
        let req = ChunkRequest {
            header: Header::new(i + 1, t),
            request_seq: i + 1,
            start_stamp_ns: t + 200_000_000,
            ..Default::default()
        };
        let (r, n) = counted(|| server.handle_request(&req, &clock, &mut chunk));
        r.unwrap();
        assert!(chunk.gate_open == 1 && chunk.is_finite());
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
    feed(&mut hist, &obs, t);
    feed(&mut hist, &obs, t + 100_000_000);
    let mut o = Observation::zeros(size.points_per_frame);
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
