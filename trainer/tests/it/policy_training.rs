//! Training learns: on a synthetic task whose action chunk depends on where an object's points
//! are, the loss falls and the sampled chunks follow each observation's own target.

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng, rngs::StdRng};
use trainer::dataset::{
    Frame, Normalization, RawSample, SampleError, TrainingSet, TrainingSetError,
};
use trainer::policy::{PolicyConfig, PolicyModel, PolicyTrainer, TrainConfig};

fn tiny() -> PolicyConfig {
    PolicyConfig {
        points_per_frame: 8,
        point_widths: vec![16],
        point_feature_dim: 16,
        proprio_widths: vec![8, 8],
        hidden_dim: 32,
        blocks: 1,
        heads: 2,
        time_embed_dim: 8,
        mlp_ratio: 2,
        ode_steps: 4,
    }
}

/// Object at (ox, oy): the points cluster there; the chunk moves from the origin to it.
fn sample(rng: &mut StdRng, ox: f32, oy: f32) -> RawSample {
    let frame = |rng: &mut StdRng| Frame {
        points: (0..32)
            .map(|_| {
                [
                    ox + rng.random_range(-0.01..0.01),
                    oy + rng.random_range(-0.01..0.01),
                    0.03,
                ]
            })
            .collect(),
        proprio: [0.0, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0],
    };
    let actions = (0..14)
        .map(|h| {
            let s = h as f32 / 13.0;
            [
                s * ox,
                s * oy,
                0.2 - 0.15 * s,
                1.0,
                0.0,
                0.0,
                0.0,
                1.0,
                0.0,
                if h > 10 { 0.0 } else { 1.0 },
            ]
        })
        .collect();
    RawSample {
        frames: vec![frame(rng), frame(rng)],
        actions,
    }
}

#[test]
fn loss_falls_and_samples_follow_the_observation() {
    let mut rng = StdRng::seed_from_u64(1);
    let targets = [(-0.1f32, -0.08f32), (0.1, 0.08)];
    let samples: Vec<RawSample> = (0..64)
        .map(|i| sample(&mut rng, targets[i % 2].0, targets[i % 2].1))
        .collect();
    let norm =
        Normalization::fit(&samples.iter().map(|s| s.downsampled(8)).collect::<Vec<_>>()).unwrap();
    let set = TrainingSet::from_samples(&samples, &norm, 8).unwrap();
    let cfg = tiny();
    let tc = TrainConfig {
        epochs: 150,
        batch_size: 16,
        learning_rate: 3e-3,
        warmup_steps: 10,
        ..TrainConfig::default()
    };
    let mut trainer = PolicyTrainer::new(PolicyModel::new(&cfg, 0).unwrap(), &tc).unwrap();
    let mut calls = 0;
    let summary = trainer.train(&set, &mut |_| calls += 1).unwrap();
    assert_eq!(calls, summary.steps);
    assert_eq!(summary.steps, 150 * 4);
    assert!(
        summary.last_epoch_loss < 0.3 * summary.first_epoch_loss,
        "loss {} → {}",
        summary.first_epoch_loss,
        summary.last_epoch_loss
    );

    // Sample with the EMA weights from fresh noise for each of the two observations: the final
    // position must be near that observation's object, far from the other.
    let dev = Device::Cpu;
    let m = 8;
    for (k, &(ox, oy)) in targets.iter().enumerate() {
        let pts = Tensor::from_vec(
            set.points[k * 2 * m * 3..(k + 1) * 2 * m * 3].to_vec(),
            (1, 2, m, 3),
            &dev,
        )
        .unwrap();
        let pro =
            Tensor::from_vec(set.proprio[k * 20..(k + 1) * 20].to_vec(), (1, 2, 10), &dev).unwrap();
        let cond = trainer.ema.encode(&pts, &pro).unwrap();
        // Seeded noise: the test must not depend on a draw it does not control.
        let noise: Vec<f32> = (0..14 * 10)
            .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        let x0 = Tensor::from_vec(noise, (1, 14, 10), &dev).unwrap();
        let chunk: Vec<f32> = trainer
            .ema
            .sample(&cond, &x0, 4)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let last: [f32; 10] = chunk[13 * 10..14 * 10].try_into().unwrap();
        let a = norm.action.denormalize(&last);
        let own = ((a[0] - ox).powi(2) + (a[1] - oy).powi(2)).sqrt();
        let other = ((a[0] + ox).powi(2) + (a[1] + oy).powi(2)).sqrt();
        assert!(
            own < 0.04 && own < other / 3.0,
            "object {k}: end ({}, {}) is {own} m from its target, {other} m from the other",
            a[0],
            a[1]
        );
    }
}

#[test]
fn bad_samples_are_refused() {
    let mut rng = StdRng::seed_from_u64(2);
    let mut s = sample(&mut rng, 0.0, 0.0);
    s.actions[3][0] = f32::NAN;
    let good = sample(&mut rng, 0.1, 0.1);
    let norm = Normalization::fit(&[good.downsampled(8)]).unwrap();
    let e = TrainingSet::from_samples(&[good.clone(), s], &norm, 8).unwrap_err();
    assert_eq!(
        e,
        TrainingSetError::Sample {
            index: 1,
            source: SampleError::NonFinite
        }
    );
    let chain = format!("{:#}", anyhow::Error::from(e));
    assert!(
        chain.contains("sample 1") && chain.contains("non-finite"),
        "{chain}"
    );
    let mut short = good;
    short.actions.pop();
    let e = TrainingSet::from_samples(&[short], &norm, 8).unwrap_err();
    let TrainingSetError::Sample { index: 0, source } = e else {
        panic!("{e:?}");
    };
    assert!(source.to_string().contains("13 actions"), "{source}");
}
