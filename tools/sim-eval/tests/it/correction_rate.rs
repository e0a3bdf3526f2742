//! Whether FlowCorrect improves success, measured where it is deterministic: on the simulated
//! clock with fixed seeds, the bundled base policy, ONNX Runtime on one thread per policy source
//! (the trainer's trunk on two: 38 s of training instead of 47 s, the same counts). At the hard
//! cell (28, the workspace's near edge, where the base policy misses the grasp) the scripted
//! teacher corrects 8 rollouts through the nudge path, 15 anchors are recorded elsewhere, the
//! trainer's library trains the adapter, and the cell is evaluated again on the same 10
//! trial seeds; an easy cell (the base policy's best of the ones tried) is evaluated with and
//! without the adapter too. The base evaluation runs beside the recording, and the two
//! evaluations with the adapter beside each other, each on its own policy source.
//!
//! Every draw (placement noise, camera noise, the policy's x0, the teacher) follows from the
//! seeds, so the counts are the same on every run on a given machine: the thresholds below
//! are claims about this fixed experiment, not about a rate. The live stack's rate is the
//! demo's (reported with its uncertainty), not a test's.

use policy::package::AdapterPackage;
use policy::runner::Adapter;
use sim_eval::evaluation::correction::{collect, correct_args, train};
use sim_eval::evaluation::{CellResult, GridOptions, PolicyChunkSource, evaluate_cell};
use std::path::{Path, PathBuf};
use tabletop::task::{TaskGeometry, TaskKind, grid_placements};
use tabletop::teacher::TeacherConfig;

/// The hard cell (0.0375, −0.60) and an easy one (−0.0375, −0.72) of the bundled policy, the
/// main job's positions (its grid on seed 1: 0/10 and 10/10).
const HARD: usize = 28;
const EASY: usize = 11;
const TRIALS: usize = 10;
const SEED: u64 = 1;

/// The base or adapted policy at one of the two cells, on the fixed seed.
fn cell(source: &mut PolicyChunkSource, i: usize) -> CellResult {
    let placement = grid_placements()[i];
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    evaluate_cell(
        g,
        placement,
        i,
        TRIALS,
        SEED,
        source,
        &GridOptions::default(),
    )
    .unwrap()
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `a` and `b` at once on two named threads (the machine's two cores), each with its own
/// policy source: every rollout reseeds its source, so the counts are those of one source
/// running both in turn.
fn both<A: Send, B: Send>(
    (src_a, a): (
        &mut PolicyChunkSource,
        impl FnOnce(&mut PolicyChunkSource) -> A + Send,
    ),
    (src_b, b): (
        &mut PolicyChunkSource,
        impl FnOnce(&mut PolicyChunkSource) -> B + Send,
    ),
) -> (A, B) {
    std::thread::scope(|s| {
        let ta = std::thread::Builder::new()
            .name("rate-a".into())
            .spawn_scoped(s, move || a(src_a))
            .unwrap();
        let rb = b(src_b);
        (ta.join().unwrap(), rb)
    })
}

#[test]
fn flowcorrect_fixes_the_hard_cell_and_keeps_the_easy_one_on_fixed_seeds() {
    let root = workspace_root();
    let policy = root.join("policies/pick-place/base");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path();
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let mut src = PolicyChunkSource::load(&policy, None, 1).unwrap();
    let mut other = PolicyChunkSource::load(&policy, None, 1).unwrap();
    let episodes = out.join("episodes");
    // The base policy's evaluation beside the recording of corrections and anchors.
    let ((base_hard, base_easy), got) = both(
        (&mut other, |s: &mut PolicyChunkSource| {
            (cell(s, HARD), cell(s, EASY))
        }),
        (&mut src, |s: &mut PolicyChunkSource| {
            let teacher = TeacherConfig::default();
            collect(g, HARD, 8, 15, SEED, teacher, s, &episodes).unwrap()
        }),
    );
    let rescued = got.corrected.iter().filter(|(r, _)| r.success()).count();
    let adapter_dir = out.join("adapter");
    let mut args = correct_args(&episodes, &policy, &adapter_dir).unwrap();
    // The machine's two cores for the trainer's trunk (the longest part of the test).
    args.threads = 2;
    let summary = train(&args, src.runner_mut()).unwrap();
    let pkg = AdapterPackage::load(&adapter_dir).unwrap();
    for s in [&mut src, &mut other] {
        let adapter = Adapter::new(&pkg, s.runner().dims(), 1).unwrap();
        s.swap_adapter(Some(adapter));
    }
    let (fixed_hard, fixed_easy) = both(
        (&mut other, |s: &mut PolicyChunkSource| cell(s, HARD)),
        (&mut src, |s: &mut PolicyChunkSource| cell(s, EASY)),
    );
    println!(
        "teacher rescued {rescued} of {}; {} anchors; {} corrections trained in {:.1} s",
        got.corrected.len(),
        got.anchors.len(),
        summary.counts.0,
        summary.train_seconds
    );
    println!(
        "cell {HARD}: {}/{TRIALS} -> {}/{TRIALS}; cell {EASY}: {}/{TRIALS} -> {}/{TRIALS}",
        base_hard.successes, fixed_hard.successes, base_easy.successes, fixed_easy.successes
    );
    assert!(
        base_hard.successes <= 2,
        "the hard cell is hard for the base policy"
    );
    assert!(
        fixed_hard.successes >= base_hard.successes + 5,
        "the adapter fixes the hard cell"
    );
    assert!(
        fixed_easy.successes + 1 >= base_easy.successes,
        "the adapter keeps the easy cell"
    );
    // Smooth commands: rt-loop's envelope (a safety net behind the trajectory generator)
    // cut under 1 % of the cycles, base and adapted, and in the corrected rollouts.
    for (name, c) in [
        ("base hard", &base_hard),
        ("base easy", &base_easy),
        ("adapted hard", &fixed_hard),
        ("adapted easy", &fixed_easy),
    ] {
        let share = c.command().clamped_share();
        println!("{name}: envelope clamped {:.2} % of cycles", 100.0 * share);
        assert!(share < 0.01, "{name}: {share}");
    }
    let mut corrected = rt_loop::command_stats::CommandStats::default();
    for (r, _) in &got.corrected {
        corrected.absorb(&r.command);
    }
    assert!(
        corrected.clamped_cycles * 100 < corrected.servo_cycles,
        "corrected: {} of {} cycles",
        corrected.clamped_cycles,
        corrected.servo_cycles
    );
}
