//! The inference process and a scripted rt-loop peer over iceoryx2.
//!
//! - Chunks equal an in-process run of the same package on the same observation and x0, and
//!   the per-chunk records (observations, x0, a_base, α, ids) land in the episode file.
//! - Adapters swapped while chunks stream: no request is lost, every one is answered in order,
//!   the switch is clean (old id, then the new id, never back), corrupt packages are rejected
//!   with a log line while serving continues, and rollback / unload work by command. How fast
//!   the chunks come is printed, not asserted (a loaded 2-core machine decides that; the
//!   latency figures come from `inference-bench`).
//!
//! Needs the `inference` binary built (`cargo build -p inference`; `tools/test.sh` builds it).

// Test scenarios read top to bottom: long test functions are allowed. (The crate root,
// main.rs, is the place for this once it is free to edit.)
#![allow(clippy::too_many_lines)]

use crate::inference_stack::*;
use inference::observation::ObservationHistory;
use inference::server::fill_chunk;
use policy::fixture::{AdapterParts, adapter_parts};
use policy::package::ADAPTER_MANIFEST;
use policy::package::{AdapterPackage, PolicyPackage};
use policy::signing::AdapterSigner;
use policy::{Adapter, Observation, PolicyRunner, Sample};
use shm_types::episode::Episode;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::inference_to_tools::ServingState;
use shm_types::trainer_to_inference::{AdapterAction, AdapterCommand};
use std::path::Path;
use std::time::{Duration, Instant};

#[test]
fn chunks_over_iceoryx2_equal_an_in_process_run_and_are_recorded() {
    let _serial = integration_tests::one_at_a_time();
    let mut stack = Stack::start("equal", |root, fx| {
        adapter_parts(fx, 4, 1, 0.0)
            .write(&root.join("adapter"))
            .unwrap();
        vec![
            "--adapter".into(),
            root.join("adapter").to_str().unwrap().into(),
        ]
    });
    let pkg = PolicyPackage::load(&stack.root.join("policy")).unwrap();
    let apkg = AdapterPackage::load(&stack.root.join("adapter")).unwrap();
    let mut local = PolicyRunner::new(&pkg, 1).unwrap();
    local.swap_adapter(Some(Adapter::new(&apkg, &pkg.manifest.dims, 1).unwrap()));
    let mut hist = ObservationHistory::new();
    let mut obs = Observation::zeros(SIZE.points_per_frame);
    let mut sample = Sample::default();
    let mut received = Vec::new();
    for k in 0..12 {
        let (req, chunk, _) = tick(&stack.peer, &mut hist, k);
        let chunk = chunk
            .unwrap_or_else(|| panic!("no chunk for request {}: {}", req.request_seq, stack.log()));
        assert_eq!(
            (
                chunk.request_seq,
                chunk.start_stamp_ns,
                chunk.observation_stamp_ns
            ),
            (
                req.request_seq,
                req.start_stamp_ns,
                req.observation_stamp_ns
            )
        );
        hist.build(chunk.observation_stamp_ns, &mut obs).unwrap();
        local.sample(&obs, &chunk.x0, &mut sample).unwrap();
        let mut want = ActionChunk::default();
        fill_chunk(&sample, &chunk.x0, local.policy_id(), &mut want).unwrap();
        assert_eq!(
            chunk.actions, want.actions,
            "chunk {k}: actions differ from the in-process run"
        );
        assert_eq!(
            (chunk.gate_alpha, chunk.gate_open),
            (want.gate_alpha, want.gate_open)
        );
        assert_eq!(
            (chunk.policy_id, chunk.adapter_id, chunk.adapter_version),
            (pkg.id(), apkg.id(), 1)
        );
        received.push((chunk, sample.actions));
    }
    // Inference reports what it served on `inference_status` (about once a second).
    let status = stack.status_where(|s| s.chunks == 12);
    assert_eq!(
        (status.failed, status.adapter(), status.adapter_id),
        (0, Some(1), apkg.id())
    );
    assert_eq!(status.serving_state(), Some(ServingState::Serving));
    stack.stop();
    let ep = Episode::read(&inference::recorder::episode_path(
        &stack.root.join("records"),
        1,
    ))
    .unwrap();
    assert_eq!(
        ep.chunks.len(),
        received.len(),
        "one chunk record per chunk"
    );
    for (rec, (chunk, a_base)) in ep.chunks.iter().zip(received.iter()) {
        assert_eq!(rec.seq, chunk.request_seq);
        assert_eq!(rec.x0, chunk.x0.to_vec());
        assert_eq!(rec.a_base, a_base.to_vec());
        assert_eq!(
            (rec.gate_alpha, rec.gate_open, rec.policy_id, rec.adapter_id),
            (
                chunk.gate_alpha,
                chunk.gate_open == 1,
                chunk.policy_id,
                chunk.adapter_id
            )
        );
        assert!(
            ep.observations
                .iter()
                .any(|o| o.stamp_ns == rec.observation_stamp_ns),
            "observation of chunk {} recorded",
            rec.seq
        );
    }
    let mut stamps: Vec<u64> = ep.observations.iter().map(|o| o.stamp_ns).collect();
    stamps.sort_unstable();
    stamps.dedup();
    assert_eq!(
        stamps.len(),
        ep.observations.len(),
        "each frame recorded once"
    );
    assert!(
        ep.observations
            .iter()
            .all(|o| (400..450).contains(&o.points.len())),
        "full clouds recorded"
    );
}

#[test]
fn adapters_swap_while_chunks_stream_and_corrupt_ones_are_rejected() {
    let _serial = integration_tests::one_at_a_time();
    let mut stack = Stack::start("swap", |root, _| {
        vec![
            "--watch".into(),
            root.join("watch").to_str().unwrap().into(),
        ]
    });
    let fx = stack.fx.clone();
    let (a_dir, b_dir) = (stack.root.join("a"), stack.root.join("watch").join("b"));
    let a = adapter_parts(&fx, 30, 1, 40.0);
    let a_sha = a.write(&a_dir).unwrap();
    let a_id = policy::package::id_from_sha256_hex(&a_sha);
    let b = adapter_parts(&fx, 31, 2, 40.0);

    // The corrupt packages: five announced, one appearing in the watched folder.
    let corrupt = |name: &str, edit: &dyn Fn(&mut AdapterParts)| {
        let mut p = a.clone();
        edit(&mut p);
        let dir = stack.root.join(name);
        let sha = p.write(&dir).unwrap();
        (dir, sha)
    };
    let mut bad = vec![
        corrupt("truncated", &|p| p.head_onnx.truncate(100)),
        corrupt("wrong-shapes", &|p| p.gate_onnx = p.head_onnx.clone()),
        corrupt("nan", &|p| {
            p.head.w2[3] = f32::NAN;
            p.rebuild_graphs(fx.dims.cond_tokens);
        }),
        corrupt("wrong-base", &|p| p.base_policy_sha256 = "ab".repeat(32)),
    ];
    let (dir, _) = corrupt("hash-mismatch", &|p| p.version = 9);
    bad.push((dir, "cd".repeat(32)));

    let mut hist = ObservationHistory::new();
    let mut phase = 0;
    let mut sent_bad = 0;
    let mut expected = (0u64, 0u64); // (current id, next id)
    let mut announced_at = Instant::now();
    let mut lost = Vec::new();
    let mut took_all = Vec::new();
    let mut k = 0u64;
    let mut next_tick = Instant::now();
    let mut announcer = None;
    while phase < 6 {
        assert!(k < 600, "script stuck in phase {phase}: {}", stack.log());
        std::thread::sleep(next_tick.saturating_duration_since(Instant::now()));
        next_tick += TICK;
        let (req, chunk, took) = tick(&stack.peer, &mut hist, k);
        k += 1;
        let Some(chunk) = chunk else {
            lost.push(req.request_seq);
            continue;
        };
        assert_eq!(
            chunk.request_seq, req.request_seq,
            "chunks answer requests in order, none lost"
        );
        took_all.push(took);
        if chunk.adapter_id == expected.1 && expected.1 != expected.0 {
            println!(
                "phase {phase}: first chunk with adapter {:016x} {} ms after the command (chunk took {took:?})",
                expected.1,
                announced_at.elapsed().as_millis()
            );
            expected.0 = expected.1;
        }
        assert_eq!(
            chunk.adapter_id, expected.0,
            "tick {k}: adapter id jumps only from the old to the new one"
        );
        let mut switch = |next: u64, cmd: Option<AdapterCommand>, expected: &mut (u64, u64)| {
            expected.1 = next;
            announced_at = Instant::now();
            if let Some(c) = cmd {
                stack.peer.adapter(&c).unwrap();
            }
        };
        match phase {
            // The first adapter arrives as `trainer correct --announce` sends it (its own
            // short-lived publisher, on a thread: it lingers until inference has read it).
            0 if k == 4 => {
                switch(a_id, None, &mut expected);
                let (prefix, dir, sha) = (stack.prefix.clone(), a_dir.clone(), a_sha.clone());
                announcer = Some(
                    std::thread::Builder::new()
                        .name("announcer".into())
                        .spawn(move || {
                            trainer::flowcorrect::announce::announce_adapter(&prefix, &dir, 1, &sha)
                        })
                        .expect("spawn announcer thread"),
                );
                phase = 1;
            }
            // One announcement per tick: the adapter subscriber keeps the newest two commands
            // between polls, and a trainer announces far more rarely than that.
            1 if expected.0 == a_id && sent_bad < bad.len() => {
                let (dir, sha) = &bad[sent_bad];
                stack.peer.adapter(&load_cmd(dir, 1, sha)).unwrap();
                sent_bad += 1;
            }
            1 if expected.0 == a_id => {
                let mut p = a.clone();
                p.lora_safetensors =
                    policy::fixture::safetensors_bytes(&[("x", vec![1], &[f32::NAN])]);
                p.write(&stack.root.join("watch").join("nan-lora")).unwrap();
                phase = 2;
            }
            2 if stack.log().matches("adapter rejected").count() == bad.len() + 1 => {
                assert_eq!(
                    chunk.adapter_id, a_id,
                    "serving continued with the good adapter"
                );
                let sha = b.write(&b_dir).unwrap();
                switch(
                    policy::package::id_from_sha256_hex(&sha),
                    None,
                    &mut expected,
                );
                phase = 3;
            }
            3 if expected.0 != a_id => {
                switch(
                    a_id,
                    Some(AdapterCommand::simple(AdapterAction::Rollback)),
                    &mut expected,
                );
                phase = 4;
            }
            4 if expected.0 == a_id => {
                switch(
                    0,
                    Some(AdapterCommand::simple(AdapterAction::Unload)),
                    &mut expected,
                );
                phase = 5;
            }
            5 if expected.0 == 0 => phase = 6,
            _ => {}
        }
    }
    announcer
        .expect("the first adapter was announced")
        .join()
        .unwrap()
        .expect("the trainer's announcement");
    // A good package announced without its hash is refused: serving stays on the base policy.
    let mut unhashed = load_cmd(&a_dir, 1, &a_sha);
    unhashed.sha256 = [0; 32];
    stack.peer.adapter(&unhashed).unwrap();
    // Chunks go on, base only, until the refusal is logged and for 5 ticks after it.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut after = 0;
    while after < 5 && Instant::now() < deadline {
        let (_, chunk, _) = tick(&stack.peer, &mut hist, k);
        k += 1;
        assert_eq!(
            chunk.map(|c| c.adapter_id),
            Some(0),
            "an unhashed adapter served"
        );
        after += stack.log().contains("announced without a sha256") as usize;
    }
    let log = stack.log();
    assert!(
        log.contains("announced without a sha256"),
        "no rejection of the unhashed announcement: {log}"
    );
    assert!(lost.is_empty(), "lost chunks for requests {lost:?}: {log}");
    took_all.sort();
    println!(
        "{} chunks during the swaps: median {:?}, max {:?} from request to chunk",
        took_all.len(),
        took_all[took_all.len() / 2],
        took_all.last().unwrap()
    );
    for (dir, _) in &bad {
        let name = dir.file_name().unwrap().to_str().unwrap();
        assert!(
            log.lines()
                .any(|l| l.contains("adapter rejected") && l.contains(name)),
            "no rejection line for {name}: {log}"
        );
    }
    assert!(
        log.contains("nan-lora"),
        "watched-folder package rejected: {log}"
    );
    stack.stop();
}

#[test]
fn only_signed_adapters_from_the_adapter_folder_serve() {
    let _serial = integration_tests::one_at_a_time();
    let signer = AdapterSigner::new(&[21; 32]);
    let public_hex = signer.public_key_hex();
    let stack = Stack::start("signed", |root, _| {
        std::fs::create_dir_all(root.join("trusted")).unwrap();
        std::fs::write(root.join("adapter.pub"), &public_hex).unwrap();
        vec![
            "--adapter-dir".into(),
            root.join("trusted").to_str().unwrap().into(),
            "--adapter-public-key".into(),
            root.join("adapter.pub").to_str().unwrap().into(),
        ]
    });
    let fx = stack.fx.clone();
    let write = |dir: &Path, seed: u64, sign_with: Option<&AdapterSigner>| {
        let sha = adapter_parts(&fx, seed, 1, 40.0).write(dir).unwrap();
        if let Some(s) = sign_with {
            let manifest = std::fs::read(dir.join(ADAPTER_MANIFEST)).unwrap();
            let (name, bytes) = s.seal(&manifest);
            std::fs::write(dir.join(name), bytes).unwrap();
        }
        sha
    };
    let trusted = stack.root.join("trusted");
    let other_key = AdapterSigner::new(&[22; 32]);
    // Refused: unsigned; signed with another key; signed right but outside the folder.
    let bad = [
        (
            trusted.join("unsigned"),
            write(&trusted.join("unsigned"), 40, None),
        ),
        (
            trusted.join("forged"),
            write(&trusted.join("forged"), 41, Some(&other_key)),
        ),
        (
            stack.root.join("elsewhere"),
            write(&stack.root.join("elsewhere"), 42, Some(&signer)),
        ),
    ];
    let good_dir = trusted.join("good");
    let good_sha = write(&good_dir, 43, Some(&signer));
    let good_id = policy::package::id_from_sha256_hex(&good_sha);
    let mut hist = ObservationHistory::new();
    let (mut sent, mut served_good, mut k) = (0, false, 0u64);
    while !served_good {
        assert!(k < 400, "the signed adapter never served: {}", stack.log());
        let (req, chunk, _) = tick(&stack.peer, &mut hist, k);
        k += 1;
        let chunk =
            chunk.unwrap_or_else(|| panic!("request {} lost: {}", req.request_seq, stack.log()));
        let rejected = stack.log().matches("adapter rejected").count();
        if chunk.adapter_id != 0 {
            assert_eq!(
                chunk.adapter_id, good_id,
                "only the signed package in the folder serves"
            );
            assert_eq!(rejected, bad.len(), "each refused package was reported");
            served_good = true;
        } else if sent < bad.len() {
            stack
                .peer
                .adapter(&load_cmd(&bad[sent].0, 1, &bad[sent].1))
                .unwrap();
            sent += 1;
        } else if rejected == bad.len() && sent == bad.len() {
            stack
                .peer
                .adapter(&load_cmd(&good_dir, 1, &good_sha))
                .unwrap();
            sent += 1;
        }
        std::thread::sleep(TICK);
    }
    let log = stack.log();
    for why in [
        "unsigned",
        "signature does not match",
        "outside the adapter folder",
    ] {
        assert!(log.contains(why), "{why:?} missing in the log:\n{log}");
    }
}
