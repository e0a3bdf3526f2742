//! The run-time guard on adapted chunks (`inference --guard-distance-m`): an installed adapter
//! whose chunk would put the arm further from its measured position than configured is rolled
//! back before that chunk goes out, and the same request is answered by the base policy from
//! the same x0; within the limit the adapter keeps serving; no guard, no check.

use crate::common::{TCP, adapted_runner, feed, policy_and_open_adapter};
use inference::server::{AdapterGuard, GuardRefusal, Server};
use policy::Observation;
use policy::adapter_check::probe_observation;
use policy::package::PolicyPackage;
use shm_types::clock::SimClock;
use shm_types::dims::K_OBS;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::ChunkRequest;
use std::path::Path;

/// A server over the fixture policy at `root` with its open-gated adapter installed.
fn server(root: &Path, guard: Option<AdapterGuard>) -> Server {
    let (_, runner) = adapted_runner(root);
    let mut s = Server::new(runner, 3);
    s.set_guard(guard);
    s
}

/// Answers `n` requests 0.1 s apart; the chunks.
fn serve(server: &mut Server, obs: &Observation, n: u64) -> Vec<ActionChunk> {
    let clock = SimClock::new(1);
    let mut t = 1_000_000_000u64;
    (1..=n)
        .map(|i| {
            feed(server.history_mut(), obs, 200, t);
            let req = ChunkRequest {
                header: Header::new(i, t),
                request_seq: i,
                start_stamp_ns: t + 200_000_000,
                ..Default::default()
            };
            let mut chunk = ActionChunk::default();
            server.handle_request(&req, &clock, &mut chunk).unwrap();
            t += 100_000_000;
            chunk
        })
        .collect()
}

/// Distance of the chunk's row due now (the newest observation's) from the measured TCP.
fn distance_now(c: &ActionChunk) -> f32 {
    let p = c.actions[K_OBS - 1].position;
    (0..3).map(|i| (p[i] - TCP[i]).powi(2)).sum::<f64>().sqrt() as f32
}

#[test]
fn an_adapter_leading_the_arm_away_is_rolled_back_and_the_base_answers() {
    let tmp = tempfile::Builder::new()
        .prefix("fc-inference-guard-")
        .tempdir()
        .unwrap();
    let root = tmp.path();
    policy_and_open_adapter(root);
    let pkg = PolicyPackage::load(&root.join("policy")).unwrap();
    let obs = probe_observation(&pkg);

    // Unguarded: the adapter serves, and its chunks say how far they lead.
    let mut free = server(root, None);
    let adapted = serve(&mut free, &obs, 3);
    assert!(
        adapted
            .iter()
            .all(|c| c.adapter_id != 0 && c.gate_open == 1)
    );
    let lead = adapted.iter().map(distance_now).fold(0.0, f32::max);
    // The base policy on the same x0 draws (a server without the adapter, same seed).
    let mut base = server(root, None);
    base.unload();
    let base_chunks = serve(&mut base, &obs, 3);

    // A limit below the adapter's lead: rolled back before its first chunk goes out, every
    // request answered, by the base policy, from the same x0.
    let mut guarded = server(
        root,
        Some(AdapterGuard {
            max_distance_m: lead * 0.5,
            max_row_step_m: 10.0,
        }),
    );
    let chunks = serve(&mut guarded, &obs, 3);
    let refused = guarded.take_refused().expect("the adapter was refused");
    assert!(
        matches!(refused.why, GuardRefusal::FarFromRobot { .. }),
        "{refused:?}"
    );
    println!("refused: {}", refused.why);
    assert_eq!(guarded.guard_rollbacks(), 1);
    assert!(guarded.runner().adapter().is_none());
    for (c, b) in chunks.iter().zip(&base_chunks) {
        assert_eq!(c.adapter_id, 0, "an adapted chunk went out");
        assert_eq!(
            (c.x0, c.actions),
            (b.x0, b.actions),
            "not the base policy's chunk"
        );
    }

    // A limit above it: the adapter keeps serving.
    let mut loose = server(
        root,
        Some(AdapterGuard {
            max_distance_m: lead * 2.0 + 1.0,
            max_row_step_m: 10.0,
        }),
    );
    let chunks = serve(&mut loose, &obs, 3);
    assert!(chunks.iter().all(|c| c.adapter_id != 0));
    assert_eq!(loose.guard_rollbacks(), 0);
}

/// A sample whose rows step `step_m` along x every 0.1 s, starting at the TCP's position.
fn stepping_sample(step_m: f32) -> policy::runner::Sample {
    let mut actions = [[0.0f32; shm_types::dims::ACTION_DIM]; shm_types::dims::H_PRED];
    for (k, row) in actions.iter_mut().enumerate() {
        row[0] = k as f32 * step_m;
    }
    policy::runner::Sample {
        x_final: actions,
        actions,
        alpha: 1.0,
        gate_open: true,
        adapter_id: 1,
        adapter_version: 1,
        max_abs_velocity: 0.0,
    }
}

#[test]
fn a_guard_at_d_lets_rows_d_apart_pass_and_refuses_farther_ones() {
    let guard = AdapterGuard::new(0.25);
    let mut obs = Observation::zeros(1);
    // The row due now (row K_OBS − 1) is where the TCP is.
    obs.proprio[K_OBS - 1][0] = (K_OBS - 1) as f32 * 0.15;
    // The bundled policy's own opening moves: rows up to 0.15 m apart.
    assert_eq!(guard.check(&stepping_sample(0.15), &obs), None);
    obs.proprio[K_OBS - 1][0] = (K_OBS - 1) as f32 * 0.3;
    assert!(matches!(
        guard.check(&stepping_sample(0.3), &obs),
        Some(GuardRefusal::Jump { row: 0, .. })
    ));
}
