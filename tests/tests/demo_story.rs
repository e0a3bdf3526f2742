//! The live story's mechanism with the real processes: `flowcorrect-demo` runs the simulator,
//! rt-loop, inference, the trainer and the scripted teacher together on loopback in real
//! time, shortened to what the mechanism needs (anchors, 2 corrected rollouts, training beside
//! live rollouts with a short stage 1, the swap rollout). The test asserts what the run's records and logs show:
//!
//! - corrected steps recorded with non-zero offsets;
//! - an adapter trained from exactly those recordings (its manifest names the episodes, and its
//!   correction count is what the trainer's own loader finds in the corrected ones), none
//!   recorded after the trainer started;
//! - inference validated and installed it (its log says so) and rt-loop ran it from between
//!   two chunks of a running rollout: base chunks first, adapted chunks after, no sequence gap,
//!   no deadline miss within 1 s of the swap but where the loop woke more than half a period
//!   late while cyclictest beside the story was also held off that long at some point (the
//!   host stalling);
//! - adapted chunks ran at the easy position too, and every chunk's gate decision is its α
//!   against the package's threshold;
//! - the replay invariant: every chunk, base and adapted, re-run from its logged x0 on its
//!   recorded observations, reproduces what rt-loop received (within 1e-5) and its gate α;
//! - the trainer's targets ([`targets`]): an anchor's is the base end point, a corrected
//!   row's that end point moved by exactly the nudge's offset in normalised space.
//!
//! Where the gate opens is learned from the live recordings, whose timing varies run to run,
//! so it is printed (α of every adapted chunk at the easy position before the grasp), not
//! asserted: in 1 run of the 17 recorded so far one such chunk had α 0.99 (a fresh-clone CI
//! run). That the edit keeps the rest as it was is asserted on the simulated clock with fixed
//! seeds (the easy cell keeps its success in `tools/sim-eval/tests/it/correction_rate.rs`).
//!
//! The order of these events is the story's design (the trainer's progress file says when it
//! is done, the announcement waits for a running rollout), not a race. Whether the adapter
//! improves success is a rate, measured on the simulated clock (`tools/sim-eval/tests/it/correction_rate.rs`)
//! and reported by the demo, not asserted here.
//!
//! It uses the stack's binaries of its own build profile (`cargo test` builds them with the
//! packages' integration tests), else the release ones.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

#[path = "demo_story/targets.rs"]
mod targets;

use demo::story_file::{LATE_START_US, StoryFile};
use policy::package::AdapterPackage;
use shm_types::episode::{Episode, EpisodeKind, list_episodes};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use trainer::dataset::corrections::{Selection, load_corrections};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The folder holding every binary of the stack: this test's own profile first (the test
/// binary lives in `<profile>/deps/`), then release.
fn bin_dir() -> Option<PathBuf> {
    let own = std::env::current_exe()
        .ok()
        .and_then(|p| Some(p.parent()?.parent()?.to_path_buf()));
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"));
    own.into_iter().chain([target.join("release")]).find(|d| {
        std::iter::once(&"flowcorrect-demo")
            .chain(&demo::stack::STACK_BINARIES)
            .all(|b| d.join(b).is_file())
    })
}

fn label<'a>(ep: &'a Episode, key: &str) -> Option<&'a str> {
    ep.meta.labels.iter().find_map(|l| l.strip_prefix(key))
}

fn stem(p: &Path) -> String {
    p.file_stem().unwrap().to_string_lossy().into_owned()
}

/// The trainer's settings for the story: short stages (40 and 60 epochs instead of 200 and
/// 300). The test checks what was trained on and how it was swapped in, not how good the edit
/// is, so a shorter training only shortens the rollouts beside it (from about three to one).
const TRAINER_CONFIG: &str = "[flow_edit]\nepochs = 40\n[gate]\nepochs = 60\n";

/// The story the test runs: what the mechanism needs and no more.
const STORY_ARGS: [&str; 11] = [
    "--plain",
    "--rollouts",
    "0",
    "--corrected",
    "2",
    "--after",
    "1",
    "--anchors",
    "8",
    "--episode-s",
    "12",
];

#[test]
fn the_story_records_corrections_trains_on_them_and_swaps_the_adapter_in_live() {
    let bins = bin_dir().expect("the stack's binaries: cargo build --workspace --bins");
    // Kept when the test fails (for the logs and the report); removed when it passes.
    let mut run = tempfile::Builder::new()
        .prefix("fc-demo-story-")
        .tempdir()
        .unwrap();
    run.disable_cleanup(true);
    let out = run.path().to_path_buf();
    let trainer_config = out.join("trainer.toml");
    std::fs::write(&trainer_config, TRAINER_CONFIG).unwrap();
    let started = std::time::Instant::now();
    let status = Command::new(bins.join("flowcorrect-demo"))
        .current_dir(workspace_root())
        .args(STORY_ARGS)
        .arg("--trainer-config")
        .arg(&trainer_config)
        .arg("--out")
        .arg(&out)
        .status()
        .expect("start flowcorrect-demo");
    let wall = started.elapsed().as_secs_f64();
    let kept = format!("(run kept in {})", out.display());
    let story = StoryFile::read(&out.join("report/story.json"))
        .unwrap_or_else(|e| panic!("{e} (demo exited with {status}) {kept}"));
    println!(
        "story: {wall:.0} s, {} rollouts beside the trainer, trainer {:?}",
        story.facts.training_rollouts,
        story.facts.trainer.as_ref().map(|t| t.elapsed_s)
    );
    for t in &story.facts.stopped_tries {
        println!(
            "rt-loop stopped by itself in episode {}: the machine held real-time threads off {:?} ms before (counted as the machine's: {})",
            t.episode, t.host_stall_ms, t.host_caused
        );
    }
    assert!(
        story.facts.complete && status.success(),
        "story incomplete (exit {status}): {:?} {kept}",
        story.facts.failure
    );

    let episodes_dir = out.join("recordings/episodes");
    let files = list_episodes(&episodes_dir).unwrap();
    let episodes: Vec<(PathBuf, Episode)> = files
        .iter()
        .map(|p| (p.clone(), Episode::read(p).unwrap()))
        .collect();
    let phase = |ph: &str| -> Vec<&(PathBuf, Episode)> {
        episodes
            .iter()
            .filter(|(_, e)| label(e, "phase:") == Some(ph))
            .collect()
    };

    // Corrections recorded: 2 corrected rollouts with masked steps (one in which the teacher
    // saw nothing to correct does not count and is followed by another), every masked step
    // with a non-zero offset.
    let corrected: Vec<&(PathBuf, Episode)> = phase("corrected")
        .into_iter()
        .filter(|(_, e)| e.meta.kind == EpisodeKind::CorrectedRollout)
        .collect();
    assert_eq!(corrected.len(), 2, "corrected rollouts {kept}");
    let masked: Vec<_> = corrected
        .iter()
        .flat_map(|(_, e)| &e.steps)
        .filter(|s| s.mask)
        .collect();
    assert!(!masked.is_empty(), "no corrected step recorded {kept}");
    assert!(
        masked
            .iter()
            .all(|s| s.offset.is_some_and(|o| o.iter().any(|v| *v != 0.0))),
        "a corrected step without an offset {kept}"
    );

    // Trained from exactly those recordings: the manifest names the episodes it used; all the
    // corrected ones are among them, none recorded after the trainer started, and its
    // correction count is what the trainer's loader finds in the corrected episodes.
    let written = story.facts.adapter.as_ref().expect("the adapter written");
    let pkg = AdapterPackage::load(&written.path).unwrap();
    assert_eq!(pkg.sha256, written.sha256, "the package announced {kept}");
    let used: BTreeSet<String> = pkg.manifest.training["episodes"]
        .as_array()
        .expect("training.episodes in adapter.toml")
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    let later: BTreeSet<String> = ["training", "swap", "after"]
        .iter()
        .flat_map(|ph| phase(ph))
        .map(|(p, _)| stem(p))
        .collect();
    let corrected_stems: Vec<String> = corrected.iter().map(|(p, _)| stem(p)).collect();
    assert!(
        corrected_stems.iter().all(|s| used.contains(s)),
        "corrected episodes {corrected_stems:?} not all in {used:?} {kept}"
    );
    assert!(
        used.is_disjoint(&later),
        "trained on episodes recorded after it started: {:?} {kept}",
        used.intersection(&later).collect::<Vec<_>>()
    );
    let on_disk: BTreeSet<String> = files.iter().map(|p| stem(p)).collect();
    assert!(used.is_subset(&on_disk), "{used:?} not all on disk {kept}");
    let only_corrected = Selection {
        episodes: corrected_stems.clone(),
        ..Selection::default()
    };
    let set = load_corrections(&episodes_dir, &only_corrected).unwrap();
    assert!(
        !set.corrections.is_empty(),
        "no corrected chunk joined {kept}"
    );
    assert_eq!(
        pkg.manifest.training["corrections"].as_integer(),
        Some(set.corrections.len() as i64),
        "corrections in the manifest vs the corrected episodes {kept}"
    );

    // Validated and installed by inference.
    let inference_log = std::fs::read_to_string(out.join("logs/inference.log")).unwrap();
    let installed = format!("installed from {}", written.path.display());
    assert!(
        inference_log.contains(&installed),
        "inference's log has no {installed:?} {kept}"
    );

    // Swapped in live: within the swap rollout, base chunks first, adapted chunks after, no
    // sequence gap, no deadline miss around the swap.
    let swap = phase("swap");
    assert_eq!(swap.len(), 1, "swap rollouts {kept}");
    let chunks = &swap[0].1.chunks;
    let first_adapted = chunks
        .iter()
        .position(|c| c.adapter_id != 0)
        .unwrap_or_else(|| panic!("no adapted chunk in the swap rollout {kept}"));
    assert!(first_adapted >= 1, "the swap rollout began adapted {kept}");
    assert!(
        chunks[first_adapted..].iter().all(|c| c.adapter_id != 0),
        "a base chunk after the swap {kept}"
    );
    assert!(
        chunks.len() - first_adapted >= 3,
        "only {} adapted chunks in the swap rollout {kept}",
        chunks.len() - first_adapted
    );
    assert!(
        chunks.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "a chunk was lost in the swap rollout {kept}"
    );
    assert_eq!(story.facts.swap_chunk_gaps, Some(0), "{kept}");
    // A miss where the loop woke more than half a period late is taken for the host's when
    // cyclictest, beside the story at the loop's priority, was also held off more than half a
    // period at some point of it (without cyclictest nothing is excused); every other miss
    // near the swap is the stack's.
    let misses = story
        .facts
        .swap_deadline_misses
        .expect("swap misses counted");
    let late = story
        .facts
        .swap_late_start_misses
        .expect("late starts counted");
    let host_stalled = story
        .facts
        .cyclictest_max_us
        .is_some_and(|m| m > LATE_START_US);
    let excused = if host_stalled { late } else { 0 };
    assert_eq!(
        misses - excused,
        0,
        "deadline misses within 1 s of the swap ({late} from a late start; cyclictest's latest \
         wake-up {:?} µs) {kept}",
        story.facts.cyclictest_max_us
    );

    // Where the edit applies: at the easy position, before the grasp (the gripper measured
    // open when the chunk began), the gate should keep the base head. A learned outcome of
    // live recordings: printed, not asserted (see the module's documentation).
    let threshold = pkg.manifest.gate_threshold;
    let easy_after: Vec<&Episode> = swap
        .iter()
        .chain(phase("after").iter())
        .map(|(_, e)| e)
        .filter(|e| label(e, "position:") == Some("easy"))
        .collect();
    assert!(
        easy_after.len() >= 2,
        "no rollout at the easy position after the swap {kept}"
    );
    let mut before_grasp = Vec::new();
    for e in &easy_after {
        // The grasp: the first step with the gripper measured closed (it opens again at the
        // place, so an open gripper alone does not say "before").
        let grasp_ns = e
            .steps
            .iter()
            .find(|s| s.measured.is_some_and(|m| m[9] < 0.5))
            .map_or(u64::MAX, |s| s.stamp_ns);
        for c in e.chunks.iter().filter(|c| c.adapter_id != 0) {
            let begins = e.steps.iter().find(|s| s.chunk_seq == c.seq);
            if begins.is_some_and(|s| s.stamp_ns < grasp_ns) {
                before_grasp.push(c.gate_alpha);
            }
        }
    }
    let closed = before_grasp.iter().filter(|a| **a < threshold).count();
    println!(
        "gate α at the easy position before the grasp: {before_grasp:?} ({closed} of {} closed)",
        before_grasp.len()
    );
    assert!(
        !before_grasp.is_empty(),
        "no adapted chunk before the grasp at the easy position {kept}"
    );
    for e in episodes.iter().map(|(_, e)| e) {
        assert!(
            e.chunks
                .iter()
                .filter(|c| c.adapter_id != 0)
                .all(|c| (c.gate_alpha >= threshold) == c.gate_open),
            "a chunk's gate decision disagrees with its α {kept}"
        );
    }

    // The replay invariant on every chunk of the live rollouts, base and adapted: re-run from
    // its logged x0 on its recorded observations, each chunk reproduces what rt-loop received,
    // and each adapted chunk its gate α and decision.
    let policy = workspace_root().join("policies/pick-place/base");
    let mut replayer =
        trainer::replay::Replayer::new(&policy, std::slice::from_ref(&written.path), 1).unwrap();
    let mut replay = trainer::replay::ReplayReport::default();
    for (p, e) in episodes
        .iter()
        .filter(|(_, e)| label(e, "phase:").is_some())
    {
        replayer.check_episode(&stem(p), e, 1e-5, &mut replay);
    }
    println!(
        "replay: {} chunks ({} adapted), worst action deviation {:.2e} ({}), worst α {:.2e}",
        replay.checked, replay.adapted, replay.worst_action, replay.worst_at, replay.worst_alpha
    );
    assert!(replay.unchecked.is_empty(), "{:?} {kept}", replay.unchecked);
    assert!(
        replay.violations.is_empty(),
        "{:?} {kept}",
        replay.violations
    );
    assert!(
        replay.gate_mismatches.is_empty(),
        "{:?} {kept}",
        replay.gate_mismatches
    );
    assert!(
        replay.adapted > 0 && replay.worst_alpha <= 1e-5,
        "{replay:?} {kept}"
    );

    // What the trainer trained on: anchors ask for no edit, corrected rows for the nudge's.
    let targets = targets::check(&episodes_dir, &policy, &mut replayer, &kept);
    println!("training targets: {targets:?}");

    let report = out.join("report");
    assert!(report.join("summary.md").is_file(), "summary.md {kept}");
    for png in ["success.png", "trajectories.png", "gate.png", "jitter.png"] {
        assert!(report.join(png).is_file(), "{png} missing {kept}");
    }
    run.disable_cleanup(false);
}
