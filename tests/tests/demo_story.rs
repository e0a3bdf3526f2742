//! The shortened story with the real processes: `flowcorrect-demo --short` runs the simulator,
//! rt-loop, inference, the trainer and the scripted teacher together on loopback; the test
//! asserts the outcome from the files the run leaves: corrections recorded, an adapter trained
//! and swapped in without a deadline miss or a lost chunk, and success at the corrected
//! position improved.
//!
//! It takes minutes (real-time rollouts, adapter training, and base-policy training when no
//! policy is bundled), so it is ignored by default:
//! `cargo build --release --workspace --bins && cargo test -p integration-tests --test demo_story -- --ignored`.

use shm_types::episode::{Episode, EpisodeKind, Outcome, list_episodes};
use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The folder holding every binary of the stack: release first, then debug.
fn bin_dir() -> Option<PathBuf> {
    let root = workspace_root();
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let needed = [
        "flowcorrect-demo",
        "ur-sim",
        "rt-loop",
        "inference",
        "trainer",
        "scene-demos",
        "scene-anchors",
    ];
    ["release", "debug"]
        .iter()
        .map(|p| target.join(p))
        .find(|d| needed.iter().all(|b| d.join(b).is_file()))
}

fn label<'a>(ep: &'a Episode, key: &str) -> Option<&'a str> {
    ep.meta.labels.iter().find_map(|l| l.strip_prefix(key))
}

#[test]
#[ignore = "runs the whole stack in real time for minutes; see the module docs"]
fn shortened_story_learns_the_correction_and_swaps_it_live() {
    let bins = bin_dir().expect("build the stack first: cargo build --release --workspace --bins");
    let out = std::env::temp_dir().join(format!("fc-demo-story-{}", std::process::id()));
    let status = Command::new(bins.join("flowcorrect-demo"))
        .current_dir(workspace_root())
        .args(["--short", "--plain", "--out"])
        .arg(&out)
        .status()
        .expect("start flowcorrect-demo");
    assert!(status.success(), "flowcorrect-demo exited with {status}");

    let story: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("report/story.json")).expect("story.json"),
    )
    .unwrap();
    assert_eq!(story["complete"], true, "story incomplete: {story}");

    let episodes: Vec<Episode> = list_episodes(&out.join("recordings/episodes"))
        .unwrap()
        .iter()
        .map(|p| Episode::read(p).unwrap())
        .collect();
    // Corrections recorded: the corrected rollouts carry masked steps with a non-zero offset.
    let corrected: Vec<&Episode> = episodes
        .iter()
        .filter(|e| label(e, "phase:") == Some("corrected"))
        .collect();
    assert!(!corrected.is_empty());
    assert!(
        corrected
            .iter()
            .any(|e| e.meta.kind == EpisodeKind::CorrectedRollout)
    );
    let masked = corrected
        .iter()
        .flat_map(|e| &e.steps)
        .filter(|s| s.mask)
        .count();
    assert!(masked > 0, "no corrected step recorded");
    assert!(
        corrected
            .iter()
            .flat_map(|e| &e.steps)
            .filter(|s| s.mask)
            .all(|s| s.offset.is_some_and(|o| o.iter().any(|v| *v != 0.0)))
    );

    // Trained and swapped live: within one rollout, chunks before from the base policy, chunks
    // after from the adapter, no sequence gap, no deadline miss.
    let swap = episodes
        .iter()
        .find(|e| label(e, "phase:") == Some("swap") && e.chunks.iter().any(|c| c.adapter_id != 0))
        .expect("a rollout in which the adapter arrived");
    assert!(
        swap.chunks.first().is_some_and(|c| c.adapter_id == 0),
        "the swap rollout started with the adapter already in"
    );
    assert!(
        swap.chunks.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "a chunk was lost across the swap"
    );
    assert_eq!(
        story["swap_deadline_misses"], 0,
        "deadline misses within 1 s of the swap"
    );
    assert_eq!(story["swap_chunk_gaps"], 0);

    // Success at the corrected (hard) position improved, and the easy one still works.
    let rate = |phase: &str, pos: &str| {
        let v: Vec<&Episode> = episodes
            .iter()
            .filter(|e| label(e, "phase:") == Some(phase) && label(e, "position:") == Some(pos))
            .collect();
        v.iter()
            .filter(|e| e.meta.outcome == Some(Outcome::Success))
            .count() as f64
            / v.len().max(1) as f64
    };
    assert!(
        rate("after", "hard") > rate("before", "hard"),
        "no improvement at the hard position"
    );
    // The edit stays where it was taught: at the easy position the gate keeps the base head
    // (whose output the package then reproduces exactly) in most chunks; without a gate the
    // edit would apply in all of them. Success there is the base policy's own and varies
    // from rollout to rollout, so it is reported, not asserted.
    let easy_chunks: Vec<_> = episodes
        .iter()
        .filter(|e| label(e, "phase:") == Some("after") && label(e, "position:") == Some("easy"))
        .flat_map(|e| &e.chunks)
        .collect();
    assert!(
        !easy_chunks.is_empty(),
        "no rollout at the easy position after the swap"
    );
    let open = easy_chunks.iter().filter(|c| c.gate_open).count();
    assert!(
        open * 3 <= easy_chunks.len(),
        "the gate opened in {open} of {} chunks at the easy position",
        easy_chunks.len()
    );
    assert!(out.join("report/summary.md").is_file());
    for png in ["success.png", "trajectories.png", "gate.png", "jitter.png"] {
        assert!(out.join("report").join(png).is_file(), "{png} missing");
    }
    std::fs::remove_dir_all(&out).ok();
}
