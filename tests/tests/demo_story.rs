//! The shortened story with the real processes: `flowcorrect-demo --short` runs the simulator,
//! rt-loop, inference, the trainer and the scripted teacher together on loopback in real time
//! (about 5 minutes); the test asserts the outcome from the files the run leaves: corrections
//! recorded, an adapter trained and swapped in without a deadline miss or a lost chunk,
//! success at the corrected position improved, and the gate keeping the base head at the
//! position that already worked.
//!
//! A real-time rollout's outcome is a random draw (the VM's scheduling, the policy's noise,
//! the teacher reacting to both), so the story runs a second time when the first run misses
//! one of these; the test fails when both runs do, and prints what each missed.
//!
//! It uses the stack's binaries of its own build profile (`cargo test` builds them with
//! `--all-targets`), else the release ones.

use shm_types::episode::{Episode, EpisodeKind, Outcome, list_episodes};
use std::path::{Path, PathBuf};
use std::process::Command;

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
            .chain(&tools::demo::stack::STACK_BINARIES)
            .all(|b| d.join(b).is_file())
    })
}

fn label<'a>(ep: &'a Episode, key: &str) -> Option<&'a str> {
    ep.meta.labels.iter().find_map(|l| l.strip_prefix(key))
}

fn ensure(ok: bool, why: impl FnOnce() -> String) -> Result<(), String> {
    if ok { Ok(()) } else { Err(why()) }
}

/// One shortened story in `out`, checked; the first thing it missed otherwise.
fn story_run(bins: &Path, out: &Path) -> Result<(), String> {
    let status = Command::new(bins.join("flowcorrect-demo"))
        .current_dir(workspace_root())
        .args(["--short", "--plain", "--out"])
        .arg(out)
        .status()
        .map_err(|e| format!("start flowcorrect-demo: {e}"))?;
    let story: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("report/story.json"))
            .map_err(|e| format!("story.json: {e} (demo exited with {status})"))?,
    )
    .map_err(|e| format!("story.json: {e}"))?;
    ensure(story["complete"] == true, || {
        format!("story incomplete (exit {status}): {story}")
    })?;
    ensure(status.success(), || {
        format!("flowcorrect-demo exited with {status}")
    })?;

    let episodes: Vec<Episode> = list_episodes(&out.join("recordings/episodes"))
        .map_err(|e| e.to_string())?
        .iter()
        .map(|p| Episode::read(p).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    // Corrections recorded: the corrected rollouts carry masked steps with a non-zero offset.
    let corrected: Vec<&Episode> = episodes
        .iter()
        .filter(|e| label(e, "phase:") == Some("corrected"))
        .collect();
    ensure(
        corrected
            .iter()
            .any(|e| e.meta.kind == EpisodeKind::CorrectedRollout),
        || "no corrected rollout recorded".into(),
    )?;
    let masked: Vec<_> = corrected
        .iter()
        .flat_map(|e| &e.steps)
        .filter(|s| s.mask)
        .collect();
    ensure(!masked.is_empty(), || "no corrected step recorded".into())?;
    ensure(
        masked
            .iter()
            .all(|s| s.offset.is_some_and(|o| o.iter().any(|v| *v != 0.0))),
        || "a corrected step without an offset".into(),
    )?;

    // Trained and swapped live: within one rollout, chunks before from the base policy, chunks
    // after from the adapter, no sequence gap, no deadline miss around the swap.
    let swap = episodes
        .iter()
        .find(|e| label(e, "phase:") == Some("swap") && e.chunks.iter().any(|c| c.adapter_id != 0))
        .ok_or_else(|| "no rollout in which the adapter arrived".to_string())?;
    ensure(
        swap.chunks.first().is_some_and(|c| c.adapter_id == 0),
        || "the swap rollout started with the adapter already in".into(),
    )?;
    ensure(
        swap.chunks.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        || "a chunk was lost across the swap".into(),
    )?;
    ensure(story["swap_chunk_gaps"] == 0, || {
        format!("chunk gaps: {}", story["swap_chunk_gaps"])
    })?;
    ensure(story["swap_deadline_misses"] == 0, || {
        format!(
            "{} deadline misses within 1 s of the swap",
            story["swap_deadline_misses"]
        )
    })?;

    // Success at the corrected (hard) position improved.
    let of = |phase: &str, pos: &str| -> Vec<&Episode> {
        episodes
            .iter()
            .filter(|e| label(e, "phase:") == Some(phase) && label(e, "position:") == Some(pos))
            .collect()
    };
    let rate = |v: &[&Episode]| {
        v.iter()
            .filter(|e| e.meta.outcome == Some(Outcome::Success))
            .count() as f64
            / v.len().max(1) as f64
    };
    let (before, after) = (of("before", "hard"), of("after", "hard"));
    ensure(!before.is_empty() && !after.is_empty(), || {
        "no rollout at the hard position before or after".into()
    })?;
    ensure(rate(&after) > rate(&before), || {
        format!(
            "no improvement at the hard position: {:.2} before, {:.2} after",
            rate(&before),
            rate(&after)
        )
    })?;

    // The edit stays where it was taught: at the easy position the gate keeps the base head
    // (whose output the package then reproduces exactly) in most chunks; without a gate the
    // edit would apply in all of them. Success there is the base policy's own and varies
    // from rollout to rollout, so it is reported, not asserted.
    let easy_chunks: Vec<_> = of("after", "easy")
        .into_iter()
        .flat_map(|e| &e.chunks)
        .collect();
    ensure(!easy_chunks.is_empty(), || {
        "no rollout at the easy position after the swap".into()
    })?;
    let open = easy_chunks.iter().filter(|c| c.gate_open).count();
    ensure(open * 3 <= easy_chunks.len(), || {
        format!(
            "the gate opened in {open} of {} chunks at the easy position",
            easy_chunks.len()
        )
    })?;

    ensure(out.join("report/summary.md").is_file(), || {
        "summary.md missing".into()
    })?;
    for png in ["success.png", "trajectories.png", "gate.png", "jitter.png"] {
        ensure(out.join("report").join(png).is_file(), || {
            format!("{png} missing")
        })?;
    }
    Ok(())
}

#[test]
fn shortened_story_learns_the_correction_and_swaps_it_live() {
    let bins = bin_dir().expect("the stack's binaries: cargo build --workspace --bins");
    let mut missed = Vec::new();
    for attempt in 1..=2 {
        let out =
            std::env::temp_dir().join(format!("fc-demo-story-{}-{attempt}", std::process::id()));
        let result = story_run(&bins, &out);
        match result {
            Ok(()) => {
                println!("story run {attempt}: every check held");
                std::fs::remove_dir_all(&out).ok();
                return;
            }
            Err(why) => {
                println!(
                    "story run {attempt} missed: {why} (run kept in {})",
                    out.display()
                );
                missed.push(why);
            }
        }
    }
    panic!("both story runs missed: {missed:?}");
}
