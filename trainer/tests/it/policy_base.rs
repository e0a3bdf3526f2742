//! `trainer base` end to end on synthetic demonstration files: windows, training, package.

use policy::package::PolicyPackage;
use rand::{Rng, SeedableRng, rngs::StdRng};
use shm_types::episode::{
    EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use std::path::Path;
use trainer::export::load_policy_model;
use trainer::policy::base::train_base;
use trainer::policy::{PolicyConfig, TrainConfig};

/// A pick-like demonstration: the cube's points sit at (ox, oy); the TCP moves above it,
/// descends, closes, lifts.
fn write_demo(path: &Path, seed: u64, task: &str) {
    let mut rng = StdRng::seed_from_u64(seed);
    let (ox, oy) = (
        rng.random_range(-0.1..0.1f32),
        rng.random_range(-0.075..0.075f32),
    );
    let meta = EpisodeMeta {
        task: task.into(),
        seed,
        kind: EpisodeKind::Demonstration,
        outcome: None,
        policy_id: 0,
        adapter_id: 0,
        config_hash: String::new(),
        labels: vec![],
    };
    let mut w = EpisodeWriter::create(path, &meta).unwrap();
    let n = 30;
    let pose = |i: usize| {
        let s = (i as f32 / 20.0).min(1.0);
        let z = if i < 20 {
            0.3 - 0.25 * s
        } else {
            0.05 + 0.02 * (i - 20) as f32
        };
        let g = if i < 22 { 1.0 } else { 0.0 };
        [s * ox, s * oy, z, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, g]
    };
    for i in 0..n {
        let points = (0..200)
            .map(|k| {
                if k < 120 {
                    [
                        ox + rng.random_range(-0.03..0.03),
                        oy + rng.random_range(-0.03..0.03),
                        0.057,
                    ]
                } else {
                    [
                        rng.random_range(-0.2..0.2),
                        rng.random_range(-0.2..0.2),
                        0.0,
                    ]
                }
            })
            .collect();
        let stamp = i as u64 * 100_000_000;
        w.observation(&ObservationRecord {
            stamp_ns: stamp,
            points,
            proprio: pose(i),
        })
        .unwrap();
        w.step(&StepRecord {
            stamp_ns: stamp,
            executed: pose(i + 1),
            a_base: None,
            offset: None,
            offset_gripper: None,
            a_corr: None,
            mask: false,
            chunk_seq: 0,
            index_in_chunk: 0,
            measured: None,
            control: None,
        })
        .unwrap();
    }
    w.finish(Outcome::Success).unwrap();
}

#[test]
fn base_trains_from_demonstration_files_and_writes_a_package() {
    let tmp = tempfile::Builder::new()
        .prefix("flowcorrect-trainer-base-")
        .tempdir()
        .unwrap();
    let root = tmp.path();
    let demos = root.join("demos");
    std::fs::create_dir_all(&demos).unwrap();
    for s in 0..3 {
        write_demo(&demos.join(format!("demo-{s}.mcap")), s, "pick-place");
    }
    let policy = PolicyConfig {
        points_per_frame: 16,
        point_widths: vec![16],
        point_feature_dim: 16,
        proprio_widths: vec![8, 8],
        hidden_dim: 16,
        blocks: 1,
        heads: 2,
        time_embed_dim: 8,
        mlp_ratio: 2,
        ode_steps: 4,
    };
    let train = TrainConfig {
        epochs: 3,
        batch_size: 32,
        ..TrainConfig::default()
    };
    let out = root.join("package");
    let mut steps = 0;
    let r = train_base(
        "pick-place",
        &demos,
        &out,
        &policy,
        &train,
        None,
        &mut |p| steps = p.step,
    )
    .unwrap();
    assert_eq!(r.demonstrations, 3);
    assert_eq!(r.summary.samples, 90);
    assert_eq!(steps, r.summary.steps);
    let pkg = PolicyPackage::load(&out).unwrap();
    assert_eq!(pkg.sha256, r.sha256);
    assert_eq!(pkg.manifest.name, "pick-place");
    assert_eq!(pkg.manifest.dims.points_per_frame, 16);
    assert_eq!(
        pkg.manifest
            .training
            .get("demonstrations")
            .and_then(|v| v.as_integer()),
        Some(3)
    );
    assert!(
        pkg.manifest
            .training
            .get("last_epoch_loss")
            .and_then(|v| v.as_float())
            .is_some_and(f64::is_finite)
    );
    // Actions span the demonstrated range (x of the cube, gripper 0/1).
    let n = &pkg.manifest.normalization;
    assert_eq!((n.action_min[9], n.action_max[9]), (0.0, 1.0));
    let (model, _, _) = load_policy_model(&out).unwrap();
    assert_eq!(model.config, policy);

    // A warm restart (`--init`) starts from the package's weights and normalisation: at a
    // vanishing learning rate its weights stay the package's, and its manifest names them.
    let still = TrainConfig {
        epochs: 1,
        learning_rate: 1e-12,
        ..train.clone()
    };
    let more = root.join("package-more");
    train_base(
        "pick-place",
        &demos,
        &more,
        &policy,
        &still,
        Some(&out),
        &mut |_| {},
    )
    .unwrap();
    let pkg2 = PolicyPackage::load(&more).unwrap();
    let field = |k: &str| pkg2.manifest.training.get(k).cloned();
    assert_eq!(field("init_sha256"), Some(r.sha256.clone().into()));
    assert_eq!(field("init_epochs"), Some(toml::Value::Integer(3)));
    assert_eq!(&pkg2.manifest.normalization, n);
    let (continued, _, _) = load_policy_model(&more).unwrap();
    let values = |m: &trainer::policy::PolicyModel| -> Vec<f32> {
        m.named_vars()
            .iter()
            .flat_map(|(_, v)| v.flatten_all().unwrap().to_vec1::<f32>().unwrap())
            .collect()
    };
    let (a, b) = (values(&model), values(&continued));
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(
        worst < 1e-6,
        "continued weights moved {worst} from the package's"
    );
    // Other sizes than the package's are refused, naming it.
    let wider = PolicyConfig {
        hidden_dim: 32,
        ..policy.clone()
    };
    let dir = root.join("p3");
    let e = train_base(
        "pick-place",
        &demos,
        &dir,
        &wider,
        &train,
        Some(&out),
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&out.display().to_string()) && e.contains("architecture"),
        "{e}"
    );

    // Another task's demonstrations are refused.
    write_demo(&demos.join("other.mcap"), 9, "pour");
    let e = train_base(
        "pick-place",
        &demos,
        &root.join("p2"),
        &policy,
        &train,
        None,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("pour"), "{e}");
}
