//! Episode files: round trip, crash safety (a killed writer loses nothing flushed), corrupt
//! files rejected with a clear error.

use shm_types::episode::{
    ChunkRecord, Episode, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome,
    StepRecord, list_episodes,
};

fn meta() -> EpisodeMeta {
    EpisodeMeta {
        task: "pick-place".into(),
        seed: 42,
        kind: EpisodeKind::CorrectedRollout,
        outcome: None,
        policy_id: u64::MAX - 5,
        adapter_id: 7,
        config_hash: "abc".into(),
        labels: vec!["cell-3-4".into()],
    }
}

fn observation(i: u64) -> ObservationRecord {
    ObservationRecord {
        stamp_ns: i * 100_000_000,
        points: (0..50)
            .map(|k| [k as f32 * 0.01, -(i as f32), 1.0 / (k as f32 + 1.0)])
            .collect(),
        proprio: [i as f32; 10],
    }
}

fn step(i: u64) -> StepRecord {
    StepRecord {
        stamp_ns: i * 100_000_000,
        executed: [0.5; 10],
        a_base: Some([0.25; 10]),
        offset: Some([0.01, 0.0, -0.02, 0.0, 0.1, 0.0]),
        offset_gripper: None,
        a_corr: Some([0.5; 10]),
        mask: i.is_multiple_of(2),
        chunk_seq: i / 10,
        index_in_chunk: (i % 10) as u32,
        measured: None,
        control: None,
    }
}

/// A fresh folder, removed when the guard drops.
fn dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-episode-{name}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn round_trip_keeps_every_record() {
    let tmp = dir("round");
    let d = tmp.path();
    let path = d.join("ep.mcap");
    let mut w = EpisodeWriter::create(&path, &meta()).unwrap();
    for i in 0..20 {
        w.observation(&observation(i)).unwrap();
        w.step(&step(i)).unwrap();
    }
    let chunk = ChunkRecord {
        seq: 3,
        start_stamp_ns: 5,
        first_index: 0,
        observation_stamp_ns: 4,
        x0: vec![[0.1; 10]; 14],
        a_base: vec![[0.2; 10]; 14],
        gate_alpha: 0.75,
        gate_open: true,
        policy_id: 9,
        adapter_id: 0,
        guide: Vec::new(),
        guide_weights: Vec::new(),
    };
    w.chunk(&chunk).unwrap();
    w.finish(Outcome::Success).unwrap();
    let e = Episode::read(&path).unwrap();
    assert!(!e.truncated);
    assert_eq!(e.meta.outcome, Some(Outcome::Success));
    assert_eq!(e.meta.policy_id, u64::MAX - 5);
    assert_eq!(e.observations.len(), 20);
    assert_eq!(e.observations[7], observation(7));
    assert_eq!(e.steps[3], step(3));
    assert_eq!(e.chunks, vec![chunk]);
    assert_eq!(list_episodes(d).unwrap(), vec![path]);
}

#[test]
fn killed_writer_loses_nothing_flushed() {
    let tmp = dir("killed");
    let d = tmp.path();
    let path = d.join("ep.mcap");
    let mut w = EpisodeWriter::create(&path, &meta()).unwrap();
    for i in 0..5 {
        w.step(&step(i)).unwrap();
    }
    w.flush().unwrap();
    // Simulate a kill: copy the file as it is on disk now, while the writer is still open.
    let snapshot = std::fs::read(&path).unwrap();
    drop(w);
    let e = Episode::from_bytes(&path, &snapshot).unwrap();
    assert!(e.truncated);
    assert_eq!(e.meta.outcome, None);
    assert_eq!(e.steps.len(), 5);
    // A cut anywhere inside the last record still yields the records before it.
    for cut in 1..40 {
        let e = Episode::from_bytes(&path, &snapshot[..snapshot.len() - cut]).unwrap();
        assert!(e.truncated);
        assert!(e.steps.len() >= 4, "cut {cut}: {} steps", e.steps.len());
    }
}

#[test]
fn corrupt_files_give_clear_errors() {
    let tmp = dir("corrupt");
    let d = tmp.path();
    let path = d.join("bad.mcap");
    std::fs::write(&path, b"not an mcap file at all").unwrap();
    let err = Episode::read(&path).unwrap_err().to_string();
    assert!(err.contains("bad.mcap"), "{err}");
    let missing = Episode::read(&d.join("missing.mcap"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("missing.mcap"), "{missing}");
    // A well-formed container whose record JSON is damaged names the channel and index.
    let good = d.join("good.mcap");
    let mut w = EpisodeWriter::create(&good, &meta()).unwrap();
    w.step(&step(1)).unwrap();
    w.finish(Outcome::Failure).unwrap();
    let mut bytes = std::fs::read(&good).unwrap();
    let needle = b"\"executed\":[";
    // The last occurrence is in the message (the first ones are in the channel schema).
    let at = bytes
        .windows(needle.len())
        .rposition(|w| w == needle)
        .unwrap();
    bytes[at + 1] = b'!';
    bytes[at + 2] = b'{';
    let err = Episode::from_bytes(&good, &bytes).unwrap_err().to_string();
    assert!(err.contains("/step"), "{err}");
}

#[test]
fn a_crafted_point_count_is_an_error_not_a_panic() {
    // 2^62 points would need 12 · 2^62 bytes: the product overflows a 64-bit count.
    let json = format!(
        r#"{{"stamp_ns":1,"point_count":{},"points":"AAAAAAAAAAAAAAAA","proprio":[0,0,0,0,0,0,0,0,0,0]}}"#,
        1u64 << 62
    );
    let err = serde_json::from_str::<ObservationRecord>(&json).unwrap_err();
    assert!(err.to_string().contains("point_count"), "{err}");
}

#[test]
fn crafted_record_lengths_are_errors_or_a_truncated_tail_never_a_panic() {
    // Found by the episode_reader fuzz target: a record claiming a length near 2^64 made the
    // MCAP reader's length arithmetic overflow; a channel record whose topic claimed 4 GiB
    // made it allocate that much.
    for name in ["crafted-record-length.mcap", "crafted-string-length.mcap"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/it/data")
            .join(name);
        let bytes = std::fs::read(&path).unwrap();
        match Episode::from_bytes(&path, &bytes) {
            Ok(ep) => assert!(ep.truncated, "{name} read as whole"),
            Err(e) => assert!(e.to_string().contains(name), "{e}"),
        }
    }
    // Every prefix of a good file reads (a killed writer) or is refused, never panics.
    let tmp = dir("prefixes");
    let d = tmp.path();
    let good = d.join("good.mcap");
    let mut w = EpisodeWriter::create(&good, &meta()).unwrap();
    for i in 0..3 {
        w.observation(&observation(i)).unwrap();
        w.step(&step(i)).unwrap();
    }
    w.finish(Outcome::Success).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    for n in 0..bytes.len() {
        let _ = Episode::from_bytes(&good, &bytes[..n]);
    }
}
