//! `trainer correct` end to end on a small real policy package and recorded episodes: the
//! adapter package it writes loads and validates in inference's adapter check, changes the
//! policy's output only where the gate opens, and moves the corrected chunks towards a_corr.

use policy::adapter_check::{DEFAULT_MAX_PROBE_VELOCITY, load_adapter};
use policy::package::PolicyPackage;
use policy::runner::{ChunkMatrix, GateMode, Observation, PolicyRunner, Sample};
use shm_types::action::Action;
use shm_types::dims::{ACTION_PERIOD_NS, H_EXEC, H_PRED, K_OBS};
use shm_types::episode::{
    ChunkRecord, Episode, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome,
    StepRecord,
};
use shm_types::normalization::Normalizer;
use shm_types::offset::Offset;
use shm_types::pose::Pose;
use std::collections::BTreeMap;
use std::path::Path;
use trainer::dataset::Normalization;
use trainer::dataset::corrections::{
    CorrectionSample, CorrectionSet, Selection, history, load_corrections,
};
use trainer::dataset::downsample::farthest_point_sample;
use trainer::export::write_policy_package;
use trainer::flowcorrect::command::correct;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::policy::{PolicyConfig, PolicyModel};

const M: usize = 8;
const OFFSET: [f64; 6] = [0.03, -0.02, 0.02, 0.0, 0.0, 0.2];

fn tiny() -> PolicyConfig {
    PolicyConfig {
        points_per_frame: M,
        point_widths: vec![16],
        point_feature_dim: 12,
        proprio_widths: vec![8, 8],
        hidden_dim: 16,
        blocks: 1,
        heads: 2,
        time_embed_dim: 8,
        mlp_ratio: 2,
        ode_steps: 4,
    }
}

/// A fresh folder for one test, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-e2e-{name}-"))
        .tempdir()
        .unwrap()
}

fn action(k: usize) -> [f32; 10] {
    let pose = Pose::new(
        nalgebra::Vector3::new(0.4 + 0.005 * k as f64, 0.1, 0.3),
        nalgebra::UnitQuaternion::identity(),
    );
    Action::new(pose, 1.0).to_policy()
}

fn corrected(a: &[f32; 10]) -> [f32; 10] {
    let b = Offset::from_vector(&nalgebra::Vector6::from_row_slice(&OFFSET), None);
    b.apply(&Action::from_policy(a).unwrap()).to_policy()
}

/// A cloud of 32 points around `centre` (the scene the gate learns to tell apart).
fn cloud(centre: [f32; 3], c: u64) -> Vec<[f32; 3]> {
    (0..32)
        .map(|i| {
            let u = ((i * 37 + c as usize * 11) % 32) as f32 / 32.0 - 0.5;
            let v = ((i * 13) % 32) as f32 / 32.0 - 0.5;
            [
                centre[0] + 0.2 * u,
                centre[1] + 0.2 * v,
                centre[2] + 0.05 * u * v,
            ]
        })
        .collect()
}

const SCENE_A: [f32; 3] = [0.6, 0.6, 0.4];
const SCENE_B: [f32; 3] = [-0.6, -0.6, 0.1];

/// An episode of `chunks` chunks of H_EXEC steps; in chunk `c` the scene is A and every
/// executed row is corrected when `corrected(c)`, otherwise the scene is B and nothing is.
pub(crate) fn write_episode(
    path: &Path,
    kind: EpisodeKind,
    chunks: u64,
    is_corrected: impl Fn(u64) -> bool,
) {
    let meta = EpisodeMeta {
        task: "pick-place".into(),
        seed: 1,
        kind,
        outcome: None,
        policy_id: 1,
        adapter_id: 0,
        config_hash: String::new(),
        labels: vec![],
    };
    let mut w = EpisodeWriter::create(path, &meta).unwrap();
    let t0 = 1_000_000_000u64;
    for c in 0..chunks {
        let start = t0 + c * H_EXEC as u64 * ACTION_PERIOD_NS;
        let fix = is_corrected(c);
        let scene = if fix { SCENE_A } else { SCENE_B };
        for back in [2, 1] {
            w.observation(&ObservationRecord {
                stamp_ns: start - back * ACTION_PERIOD_NS,
                points: cloud(scene, c * 2 + back),
                proprio: action(c as usize * H_EXEC),
            })
            .unwrap();
        }
        let a_base: Vec<[f32; 10]> = (0..H_PRED)
            .map(|k| action(c as usize * H_EXEC + k))
            .collect();
        let x0: Vec<[f32; 10]> = (0..H_PRED)
            .map(|k| {
                std::array::from_fn(|j| (((k * 7 + j * 3 + c as usize) % 11) as f32 - 5.0) / 5.0)
            })
            .collect();
        w.chunk(&ChunkRecord {
            seq: c,
            start_stamp_ns: start,
            first_index: 0,
            observation_stamp_ns: start - ACTION_PERIOD_NS,
            x0,
            a_base: a_base.clone(),
            gate_alpha: 0.0,
            gate_open: false,
            policy_id: 1,
            adapter_id: 0,
            guide: Vec::new(),
            guide_weights: Vec::new(),
        })
        .unwrap();
        for (i, base) in a_base.iter().enumerate().take(H_EXEC) {
            let a_corr = if fix { corrected(base) } else { *base };
            w.step(&StepRecord {
                stamp_ns: start + i as u64 * ACTION_PERIOD_NS + 1_000,
                executed: a_corr,
                a_base: Some(*base),
                offset: fix.then_some(OFFSET),
                offset_gripper: None,
                a_corr: Some(a_corr),
                mask: fix,
                chunk_seq: c,
                index_in_chunk: i as u32,
                measured: None,
                control: None,
            })
            .unwrap();
        }
    }
    w.finish(Outcome::Success).unwrap();
}

/// The runner's observation for a sample (the same downsampling the trainer's encoder uses).
fn observation(s: &CorrectionSample) -> Observation {
    observation_of(&s.observations)
}

/// The runner's observation for K frames, oldest first.
fn observation_of(frames: &[ObservationRecord]) -> Observation {
    let mut obs = Observation::zeros(M);
    for (k, o) in frames.iter().enumerate() {
        let pts = farthest_point_sample(&o.points, M);
        obs.points[k * M..(k + 1) * M].copy_from_slice(&pts);
        obs.proprio[k] = o.proprio;
        obs.stamps_ns[k] = o.stamp_ns;
    }
    assert_eq!(frames.len(), K_OBS);
    obs
}

/// Rewrites the episode at `path` as the base policy of `runner` would have produced it: each
/// chunk's rows are what the policy computes from the chunk's x0 on its observations (decoded
/// as rt-loop decodes them), each step runs its row (moved by [`OFFSET`] where corrected). The
/// trainer's replay check refuses rows the policy did not compute.
fn record_policy_rows(path: &Path, runner: &mut PolicyRunner) {
    let ep = Episode::read(path).unwrap();
    let mut w = EpisodeWriter::create(path, &ep.meta).unwrap();
    for o in &ep.observations {
        w.observation(o).unwrap();
    }
    let mut rows: BTreeMap<u64, Vec<[f32; 10]>> = BTreeMap::new();
    let mut out = Sample::default();
    for c in &ep.chunks {
        let obs = observation_of(&history(&ep, c).unwrap());
        let x0: ChunkMatrix = std::array::from_fn(|k| c.x0[k]);
        runner.sample(&obs, &x0, &mut out).unwrap();
        let decoded: Vec<[f32; 10]> = out
            .actions
            .iter()
            .map(|a| Action::from_policy(a).unwrap().to_policy())
            .collect();
        w.chunk(&ChunkRecord {
            a_base: decoded.clone(),
            ..c.clone()
        })
        .unwrap();
        rows.insert(c.seq, decoded);
    }
    for s in &ep.steps {
        let base = rows[&s.chunk_seq][s.index_in_chunk as usize];
        let a_corr = if s.mask { corrected(&base) } else { base };
        w.step(&StepRecord {
            executed: a_corr,
            a_base: Some(base),
            a_corr: Some(a_corr),
            ..s.clone()
        })
        .unwrap();
    }
    w.finish(ep.meta.outcome.unwrap()).unwrap();
}

fn x0(s: &CorrectionSample) -> ChunkMatrix {
    std::array::from_fn(|k| s.x0[k])
}

/// The rows decoded as rt-loop decodes them (6D rotation re-orthonormalised).
fn decoded(a: &ChunkMatrix) -> ChunkMatrix {
    std::array::from_fn(|k| Action::from_policy(&a[k]).unwrap().to_policy())
}

fn distance(a: &ChunkMatrix, b: &[[f32; 10]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| ((p - q) as f64).powi(2)))
        .sum::<f64>()
        .sqrt()
}

/// A tiny base policy package (untrained weights) at `base_dir`.
fn write_base(base_dir: &Path) {
    let norm = Normalization {
        action: Normalizer::new([-1.5; 10], [1.5; 10]).unwrap(),
        proprio: Normalizer::new([-1.5; 10], [1.5; 10]).unwrap(),
        point: Normalizer::new([-1.0, -1.0, 0.0], [1.0, 1.0, 0.5]).unwrap(),
    };
    let model = PolicyModel::new(&tiny(), 5).unwrap();
    write_policy_package(base_dir, "pick-place", &model, &norm, toml::Table::new()).unwrap();
}

/// With the adapter in `runner`, the corrected chunks of `set` move towards a_corr with the
/// gate open, and the others come out as the base policy's with the gate closed.
fn check_gated_edit(runner: &mut PolicyRunner, set: &CorrectionSet) {
    let (mut with, mut without) = (Sample::default(), Sample::default());
    for s in &set.corrections {
        let (obs, x0) = (observation(s), x0(s));
        runner.sample(&obs, &x0, &mut with).unwrap();
        runner
            .sample_with(&obs, &x0, GateMode::ForceClosed, &mut without)
            .unwrap();
        assert!(
            with.gate_open,
            "gate closed on a corrected chunk (α {})",
            with.alpha
        );
        // The target the trainer trains on: the base policy's own rows moved by the
        // correction's edit (a_corr and a_base are rt-loop's decoded rows).
        let target: Vec<[f32; 10]> = (0..H_PRED)
            .map(|k| {
                std::array::from_fn(|j| without.actions[k][j] + s.a_corr[k][j] - s.a_base[k][j])
            })
            .collect();
        assert!(distance(&decoded(&without.actions), &s.a_base) < 1e-4);
        let (d_with, d_without) = (
            distance(&with.actions, &target),
            distance(&without.actions, &target),
        );
        assert!(
            d_with < 0.5 * d_without,
            "the adapter did not move the chunk towards a_corr: {d_with} vs {d_without}"
        );
    }
    for s in set.anchors.iter().chain(&set.uncorrected) {
        let (obs, x0) = (observation(s), x0(s));
        runner.sample(&obs, &x0, &mut with).unwrap();
        runner
            .sample_with(&obs, &x0, GateMode::ForceClosed, &mut without)
            .unwrap();
        assert!(
            !with.gate_open,
            "gate open on an uncorrected chunk (α {})",
            with.alpha
        );
        assert_eq!(
            with.actions, without.actions,
            "output changed where the gate is closed"
        );
    }
}

/// A tiny base policy in `root/base` and, in `root/episodes`, one corrected rollout (chunks 1
/// and 2 corrected of 4) and one uncorrected one (3 chunks): the folders.
pub(crate) fn base_and_episodes(root: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let base_dir = root.join("base");
    write_base(&base_dir);
    let data = root.join("episodes");
    std::fs::create_dir_all(&data).unwrap();
    write_episode(
        &data.join("a-corrected.mcap"),
        EpisodeKind::CorrectedRollout,
        4,
        |c| c == 1 || c == 2,
    );
    write_episode(&data.join("b-anchor.mcap"), EpisodeKind::Rollout, 3, |_| {
        false
    });
    let mut runner = PolicyRunner::new(&PolicyPackage::load(&base_dir).unwrap(), 1).unwrap();
    for e in ["a-corrected.mcap", "b-anchor.mcap"] {
        record_policy_rows(&data.join(e), &mut runner);
    }
    (base_dir, data)
}

#[test]
fn correct_writes_an_adapter_that_acts_only_where_the_gate_opens() {
    policy::runtime::init().unwrap();
    let tmp = temp("run");
    let root = tmp.path();
    let (base_dir, data) = base_and_episodes(root);

    let out = root.join("adapter");
    let mut cfg = FlowCorrectConfig::new(&data, &base_dir, &out);
    cfg.flow_edit.epochs = 150;
    cfg.gate.epochs = 200;
    let summary = correct(&cfg).unwrap();
    assert_eq!(summary.counts, (2, 3, 2));
    assert_eq!(summary.version, 1);
    let fe = &summary.adapter.flow_edit.epoch_loss;
    assert!(
        fe.last().unwrap() < &(0.5 * fe[0]),
        "stage 1 loss did not fall: {} → {}",
        fe[0],
        fe.last().unwrap()
    );

    // The package loads and validates as inference would before swapping it in.
    let policy = PolicyPackage::load(&base_dir).unwrap();
    let mut probe = PolicyRunner::new(&policy, 1).unwrap();
    let adapter = load_adapter(&out, &policy, &mut probe, 1, DEFAULT_MAX_PROBE_VELOCITY).unwrap();
    assert_eq!(adapter.sha256, summary.sha256);
    let mut runner = PolicyRunner::new(&policy, 1).unwrap();
    runner.swap_adapter(Some(adapter));

    let set = load_corrections(&data, &Selection::default()).unwrap();
    check_gated_edit(&mut runner, &set);

    // Continued training writes the next version for the same base policy.
    cfg.resume = true;
    cfg.flow_edit.epochs = 20;
    cfg.gate.epochs = 20;
    let again = correct(&cfg).unwrap();
    assert_eq!(again.version, 2);
}

#[test]
fn correct_without_corrections_is_refused() {
    policy::runtime::init().unwrap();
    let tmp = temp("none");
    let root = tmp.path();
    let base_dir = root.join("base");
    write_base(&base_dir);
    let data = root.join("episodes");
    std::fs::create_dir_all(&data).unwrap();
    write_episode(&data.join("b-anchor.mcap"), EpisodeKind::Rollout, 2, |_| {
        false
    });
    let out = root.join("adapter");
    let err = correct(&FlowCorrectConfig::new(&data, &base_dir, &out)).unwrap_err();
    assert!(
        format!("{err:#}").contains("no corrected chunks"),
        "{err:#}"
    );
    assert!(!out.exists(), "nothing may be written on failure");
}
