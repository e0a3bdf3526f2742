//! The report from synthetic episodes: every picture is drawn, the summary counts right.

use super::*;
use shm_types::episode::{ChunkRecord, EpisodeKind, EpisodeMeta, StepControl, StepRecord};

fn episode(kind: EpisodeKind, outcome: Outcome, t0: u64, corrected: bool, adapter: u64) -> Episode {
    let steps = (0..60u64)
        .map(|i| {
            let base = [
                0.1 * i as f32 / 60.0,
                -0.7,
                0.3 - 0.002 * i as f32,
                1.0,
                0.0,
                0.0,
                0.0,
                -1.0,
                0.0,
                1.0,
            ];
            let mut exec = base;
            let mask = corrected && (20..40).contains(&i);
            if mask {
                exec[1] += 0.01;
            }
            StepRecord {
                stamp_ns: t0 + i * 100_000_000,
                executed: exec,
                a_base: Some(base),
                offset: Some([0.0, if mask { 0.01 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0]),
                offset_gripper: None,
                a_corr: Some(exec),
                mask,
                chunk_seq: i / 10,
                index_in_chunk: (i % 10) as u32,
                measured: None,
                // 125 Hz against 10 Hz; the first step carries the wait for the first chunk.
                control: Some(StepControl {
                    cycles: if i == 0 { 40 } else { 12 },
                    clamped_cycles: u32::from(mask),
                    // The opening move lags by 5 cm, the rest by a millimetre or two.
                    max_deviation_m: if i < 5 {
                        0.05
                    } else if mask {
                        0.002
                    } else {
                        0.001
                    },
                }),
            }
        })
        .collect();
    let chunks = (0..6u64)
        .map(|k| ChunkRecord {
            seq: k,
            start_stamp_ns: t0 + k * 1_000_000_000,
            first_index: 0,
            observation_stamp_ns: 0,
            x0: vec![[0.0; 10]; 14],
            a_base: vec![[0.0; 10]; 14],
            gate_alpha: if adapter != 0 && k >= 3 { 0.9 } else { 0.1 },
            gate_open: adapter != 0 && k >= 3,
            policy_id: 1,
            adapter_id: if k >= 3 { adapter } else { 0 },
            guide: Vec::new(),
            guide_weights: Vec::new(),
        })
        .collect();
    Episode {
        path: "x.mcap".into(),
        meta: EpisodeMeta {
            task: "pick-place".into(),
            seed: 0,
            kind,
            outcome: Some(outcome),
            policy_id: 1,
            adapter_id: adapter,
            config_hash: String::new(),
            labels: vec![],
        },
        observations: vec![],
        steps,
        chunks,
        truncated: false,
    }
}

fn story() -> ReportInput {
    let mk = |name: &str, phase, position: &str, ep| StoryEpisode {
        name: name.into(),
        phase,
        position: position.into(),
        episode: ep,
    };
    let s = 10_000_000_000u64;
    ReportInput {
        title: "test".into(),
        episodes: vec![
            mk(
                "01",
                Phase::Before,
                "hard",
                episode(EpisodeKind::Rollout, Outcome::Failure, 0, false, 0),
            ),
            mk(
                "02",
                Phase::Before,
                "easy",
                episode(EpisodeKind::Rollout, Outcome::Success, s, false, 0),
            ),
            mk(
                "03",
                Phase::Corrected,
                "hard",
                episode(
                    EpisodeKind::CorrectedRollout,
                    Outcome::Success,
                    2 * s,
                    true,
                    0,
                ),
            ),
            mk(
                "04",
                Phase::Swap,
                "easy",
                episode(EpisodeKind::Rollout, Outcome::Success, 3 * s, false, 9),
            ),
            mk(
                "05",
                Phase::After,
                "hard",
                episode(EpisodeKind::Rollout, Outcome::Success, 4 * s, false, 9),
            ),
            mk(
                "06",
                Phase::After,
                "easy",
                episode(EpisodeKind::Rollout, Outcome::Success, 5 * s, false, 9),
            ),
        ],
        telemetry: (0..50)
            .map(|i| TelemetrySample {
                stamp_ns: i * 200_000_000,
                wake_p99_us: 20.0 + i as f64,
                wake_max_us: 60.0 + 2.0 * i as f64,
                // Two rt-loop runs of 25 samples each; the whole-run p99 grows along each.
                cycles: (i % 25 + 1) * 25,
                wake_run_p99_us: if i < 25 { 100.0 + i as f64 } else { 300.0 },
                ..Default::default()
            })
            .collect(),
        log: vec!["ran".into()],
        timings: vec![("whole demo".into(), 12.0)],
        exits: vec!["inference: exit code 0".into()],
        recordings: Some("../recordings/episodes".into()),
        cyclictest: Some(Ok(rt_loop::cyclictest::LatencySummary {
            samples: 5000,
            p50_us: 50.0,
            p99_us: 200.0,
            p999_us: 400.0,
            max_us: 900.0,
            misses: 0,
        })),
    }
}

#[test]
fn success_counts_per_phase_and_position() {
    let s = story();
    assert_eq!(positions(&s), vec!["hard".to_owned(), "easy".to_owned()]);
    assert_eq!(success_of(&s, Phase::Before, "hard"), (0, 1));
    assert_eq!(success_of(&s, Phase::After, "hard"), (1, 1));
    assert_eq!(success_of(&s, Phase::Before, "nowhere"), (0, 0));
}

#[test]
fn histogram_bins_and_clamps() {
    assert_eq!(
        figures::histogram(&[0.0, 1.0, 9.9, 10.0, 50.0, f64::NAN, -3.0], 2, 20.0),
        vec![4, 2]
    );
}

#[test]
fn writes_every_picture_and_the_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("report");
    let files = write_report(&dir, &story()).unwrap();
    assert!(files.figure_errors.is_empty(), "{:?}", files.figure_errors);
    assert_eq!(files.figures.len(), 4);
    for f in &files.figures {
        let bytes = std::fs::read(f).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG"),
            "{} is not a PNG",
            f.display()
        );
        assert!(bytes.len() > 5_000, "{} is nearly empty", f.display());
    }
    let md = std::fs::read_to_string(&files.summary).unwrap();
    assert!(
        md.contains(
            "| hard | 0/1 (0 %, 95 % CI 0–79 %) | – | 1/1 (100 %, 95 % CI 21–100 %) | 1/1 (100 %, 95 % CI 21–100 %) |"
        ),
        "{md}"
    );
    assert!(
        md.contains(
            "| easy | 1/1 (100 %, 95 % CI 21–100 %) | – | – | 1/1 (100 %, 95 % CI 21–100 %) |"
        ),
        "{md}"
    );
    assert!(md.contains("![gate.png](gate.png)"));
    assert!(md.contains("50 telemetry windows"));
    // The last sample of each run: 124 µs and 300 µs, against cyclictest's 200 µs.
    assert_eq!(story().run_wake_p99s(), vec![124.0, 300.0]);
    assert!(
        md.contains("(2 runs, 5 µs resolution): median 124 µs, worst 300 µs. cyclictest beside the story (SCHED_FIFO 80, 8 ms period, 5000 wake-ups): p99 200 µs, max 900 µs; rt-loop's median run is 0.62× and its worst 1.50× cyclictest's p99."),
        "{md}"
    );
    // Each corrected episode's 20 corrected steps had one clamped cycle each.
    let input = story();
    let n = |c: bool| {
        input
            .episodes
            .iter()
            .filter(|e| (e.corrected_steps() > 0) == c)
            .count()
    };
    let cycles = |k: usize| k * (40 + 59 * 12);
    assert!(md.contains(&format!(
        "Rollouts without a correction: the envelope clamped 0 of {} cycles (0.00 %); the command's largest distance from the corrected target 50.0 mm (0 of {} rollouts within 5 mm), 1.0 mm after each rollout's opening move (its first 1.5 s); timing aside, off the way the target went (the nearest point of its last 2 s) by 0.0 mm at most, 0.0 mm in the median rollout ({} of {} within 5 mm), trailing it by 0.00 s in the median rollout's median step.",
        cycles(n(false)),
        n(false),
        n(false),
        n(false)
    )), "{md}");
    assert!(
        md.contains("The distance is how far the command lags the policy's target"),
        "{md}"
    );
    assert!(
        md.contains(&format!(
            "Rollouts with a correction: the envelope clamped {} of {} cycles",
            20 * n(true),
            cycles(n(true))
        )),
        "{md}"
    );
    assert!(
        md.contains("| 20 of 748 cycles (2.7 %) | 50.0 mm |"),
        "{md}"
    );
    assert!(
        md.contains("2.0 mm after each rollout's opening move (its first 1.5 s); timing aside"),
        "{md}"
    );
    if std::env::var_os("KEEPREPORT").is_some() {
        eprintln!("report kept in {}", tmp.keep().join("report").display());
    }
}

#[test]
fn a_missing_input_is_reported_not_fatal() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("report");
    let files = write_report(
        &dir,
        &ReportInput {
            log: vec!["not run: missing binaries".into()],
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(files.figures.len(), 0);
    assert_eq!(files.figure_errors.len(), 4);
    let md = std::fs::read_to_string(&files.summary).unwrap();
    assert!(md.contains("not run: missing binaries"));
    assert!(md.contains("not drawn: jitter.png"));
}

#[test]
fn wilson_intervals_match_known_values() {
    use super::summary::wilson_interval;
    assert_eq!(wilson_interval(3, 0), None);
    let close =
        |(a, b): (f64, f64), (c, d): (f64, f64)| (a - c).abs() < 5e-4 && (b - d).abs() < 5e-4;
    assert!(close(wilson_interval(4, 5).unwrap(), (0.3755, 0.9638)));
    assert!(close(wilson_interval(0, 5).unwrap(), (0.0, 0.4345)));
    assert!(close(wilson_interval(5, 5).unwrap(), (0.5655, 1.0)));
    assert!(close(wilson_interval(9, 10).unwrap(), (0.5958, 0.9821)));
}

#[test]
fn a_later_stage_is_absorbed_whole() {
    let mut first = ReportInput {
        title: "demo".into(),
        log: vec!["set-up".into()],
        ..ReportInput::default()
    };
    let later = story();
    let (episodes, telemetry, log) = (later.episodes.len(), later.telemetry.len(), later.log.len());
    first.absorb(later);
    assert_eq!(first.title, "demo");
    assert_eq!(first.episodes.len(), episodes);
    assert_eq!(first.telemetry.len(), telemetry);
    assert_eq!(first.log.len(), 1 + log);
    assert_eq!(first.log[0], "set-up");
    assert_eq!(first.exits, vec!["inference: exit code 0".to_owned()]);
    assert_eq!(first.recordings, Some("../recordings/episodes".into()));
    // The reference latency of the story reaches the report.
    assert!(matches!(first.cyclictest, Some(Ok(c)) if c.p99_us == 200.0));
}
