//! The training loop: flow matching plus ManiFlow's consistency objective, AdamW with warm-up
//! and cosine decay, and an EMA copy of the weights (used for the consistency targets and
//! exported).
//!
//! Per batch, a fraction `1 − c` is flow matching: `t ~ 0.999·Beta(1, 1.5)`, `Δt = 0`,
//! `x_t = (1−t)x₀ + t·x₁`, target `x₁ − x₀`. The rest is consistency: `t ∈ {0, 0.1, …, 0.9}`,
//! `Δt ~ U(0, 1)`, `t' = min(t + Δt, 1)`; the EMA network (no gradient) predicts `v̄` at
//! `(x_t', t', Δt)`, `x̂₁ = x_t' + (1−t')·v̄`, and the online network at `(x_t, t, Δt)` is
//! regressed onto `(x̂₁ − x_t)/(1−t)`. The two mean squared errors are added.

use super::config::TrainConfig;
use super::model::PolicyModel;
use crate::dataset::TrainingSet;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, PROPRIO_DIM};

/// Where training stands, for progress display.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Optimiser steps done.
    pub step: usize,
    /// Steps in all.
    pub total_steps: usize,
    /// Current epoch (0-based).
    pub epoch: usize,
    /// Epochs in all.
    pub epochs: usize,
    /// Loss of the last step.
    pub loss: f32,
    /// Mean loss of the epoch so far.
    pub epoch_loss: f32,
}

/// What a training run did.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSummary {
    /// Training samples.
    pub samples: usize,
    /// Passes over the samples.
    pub epochs: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Mean loss of the first epoch.
    pub first_epoch_loss: f32,
    /// Mean loss of the last epoch.
    pub last_epoch_loss: f32,
    /// Wall time, s.
    pub wall_s: f64,
}

/// An online model, its EMA copy and the optimiser state.
pub struct PolicyTrainer {
    /// The model gradients update.
    pub model: PolicyModel,
    /// EMA of the model's weights.
    pub ema: PolicyModel,
    config: TrainConfig,
    optimizer: AdamW,
    step: usize,
    rng: StdRng,
}

/// One batch as host arrays.
struct Batch {
    points: Vec<f32>,
    proprio: Vec<f32>,
    x1: Vec<f32>,
}

/// The sampled times of one batch (one value per sample).
struct BatchTimes {
    /// Time t of `x_t`.
    t: Vec<f32>,
    /// Step size Δt (0 for flow matching samples).
    dt: Vec<f32>,
    /// `t' = min(t + Δt, 1)` of the consistency samples (0 for the others).
    t2: Vec<f32>,
}

/// What one training step computes its targets and loss from.
struct StepInputs<'a> {
    /// Points `[B, K, M, 3]`.
    points: &'a Tensor,
    /// Proprio `[B, K, P]`.
    proprio: &'a Tensor,
    /// Noise `x₀`, `[B, H, A]` row-major.
    x0: &'a [f32],
    /// Action chunks `x₁`, `[B, H, A]` row-major.
    x1: &'a [f32],
    /// `x_t`, `[B, H, A]` row-major.
    xt: &'a [f32],
    /// The times of each sample.
    times: &'a BatchTimes,
    /// How many of the first samples are flow matching samples.
    n_fm: usize,
}

/// Values of one action chunk, H × A.
const CHUNK: usize = H_PRED * ACTION_DIM;

/// `(1−t)·x₀ + t·x₁` of the samples `rows`, each at its own time `t[i]`, row-major.
fn interpolate(x0: &[f32], x1: &[f32], t: &[f32], rows: std::ops::Range<usize>) -> Vec<f32> {
    rows.flat_map(|i| {
        (0..CHUNK).map(move |j| (1.0 - t[i]) * x0[i * CHUNK + j] + t[i] * x1[i * CHUNK + j])
    })
    .collect()
}

impl PolicyTrainer {
    /// Starts training `model` (the EMA starts as a copy of it).
    pub fn new(model: PolicyModel, config: &TrainConfig) -> anyhow::Result<Self> {
        config.validate()?;
        let ema = PolicyModel::new(&model.config, 0)?;
        ema.copy_from(&model)?;
        let params = ParamsAdamW {
            lr: config.learning_rate,
            beta1: config.beta1,
            beta2: config.beta2,
            eps: 1e-8,
            weight_decay: config.weight_decay,
        };
        let vars = model.named_vars().into_iter().map(|(_, v)| v).collect();
        let optimizer = AdamW::new(vars, params)?;
        Ok(Self {
            model,
            ema,
            config: config.clone(),
            optimizer,
            step: 0,
            rng: StdRng::seed_from_u64(config.seed ^ 0x5eed),
        })
    }

    /// Optimiser steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    fn learning_rate(&self, total: usize) -> f64 {
        let peak = self.config.learning_rate;
        let w = self.config.warmup_steps;
        if self.step < w {
            return peak * (self.step + 1) as f64 / w as f64;
        }
        let p = (self.step - w) as f64 / (total.saturating_sub(w)).max(1) as f64;
        peak * 0.5 * (1.0 + (std::f64::consts::PI * p.min(1.0)).cos())
    }

    fn gather(&mut self, set: &TrainingSet, idx: &[usize]) -> Batch {
        let m = set.points_per_frame;
        let pts = K_OBS * m * 3;
        let mut b = Batch {
            points: Vec::new(),
            proprio: Vec::new(),
            x1: Vec::new(),
        };
        let jitter = self.config.point_jitter as f32;
        let proprio_jitter = self.config.proprio_jitter as f32;
        let per = K_OBS * PROPRIO_DIM;
        for &i in idx {
            let points = &set.points[i * pts..(i + 1) * pts];
            extend_jittered(&mut b.points, points, jitter, &mut self.rng);
            let proprio = &set.proprio[i * per..(i + 1) * per];
            extend_jittered(&mut b.proprio, proprio, proprio_jitter, &mut self.rng);
            b.x1.extend_from_slice(&set.actions[i * CHUNK..(i + 1) * CHUNK]);
        }
        b
    }

    /// One optimiser step on the samples `idx` of `set` at learning rate `lr`; returns the loss.
    /// The first `1 − c` of the batch are flow matching samples, the rest consistency samples.
    pub fn train_step(&mut self, set: &TrainingSet, idx: &[usize], lr: f64) -> anyhow::Result<f32> {
        let dev = Device::Cpu;
        let bsz = idx.len();
        let m = set.points_per_frame;
        let n_ct = ((bsz as f64) * self.config.consistency_fraction).round() as usize;
        let n_fm = bsz - n_ct;
        let batch = self.gather(set, idx);
        let x0: Vec<f32> = (0..bsz * CHUNK)
            .map(|_| StandardNormal.sample(&mut self.rng))
            .collect();
        let times = self.sample_times(bsz, n_fm);
        let xt = interpolate(&x0, &batch.x1, &times.t, 0..bsz);
        let mut target: Vec<f32> = batch.x1.iter().zip(&x0).map(|(x1, x0)| x1 - x0).collect();
        let points = Tensor::from_vec(batch.points, (bsz, K_OBS, m, 3), &dev)?;
        let proprio = Tensor::from_vec(batch.proprio, (bsz, K_OBS, PROPRIO_DIM), &dev)?;
        let inputs = StepInputs {
            points: &points,
            proprio: &proprio,
            x0: &x0,
            x1: &batch.x1,
            xt: &xt,
            times: &times,
            n_fm,
        };
        if n_ct > 0 {
            self.consistency_targets(&inputs, &mut target)?;
        }
        let loss = self.loss(&inputs, target)?;
        let value = loss.to_scalar::<f32>()?;
        if !value.is_finite() {
            anyhow::bail!("training diverged at step {}: loss {value}", self.step);
        }
        self.optimizer.set_learning_rate(lr);
        self.optimizer.backward_step(&loss)?;
        self.step += 1;
        self.update_ema()?;
        Ok(value)
    }

    /// The times of a batch of `bsz` samples whose first `n_fm` are flow matching samples
    /// (`t ~ 0.999·Beta(1, 1.5)`, `Δt = 0`) and the rest consistency samples (`t ∈ {0, 0.1,
    /// …, 0.9}`, `Δt ~ U(0, 1)`, `t' = min(t + Δt, 1)`).
    fn sample_times(&mut self, bsz: usize, n_fm: usize) -> BatchTimes {
        let mut times = BatchTimes {
            t: vec![0f32; bsz],
            dt: vec![0f32; bsz],
            t2: vec![0f32; bsz],
        };
        for i in 0..bsz {
            if i < n_fm {
                let u: f64 = self.rng.random_range(0.0..1.0);
                times.t[i] = (0.999 * (1.0 - (1.0 - u).powf(1.0 / 1.5))) as f32;
            } else {
                times.t[i] = self.rng.random_range(0..10u32) as f32 / 10.0;
                times.dt[i] = self.rng.random_range(0.0..1.0f32);
                times.t2[i] = (times.t[i] + times.dt[i]).min(1.0);
            }
        }
        times
    }

    /// Replaces the targets of the consistency samples (those after the first `n_fm`) with
    /// `(x̂₁ − x_t)/(1−t)`, `x̂₁ = x_t' + (1−t')·v̄` from the EMA network at `(x_t', t', Δt)`
    /// (no gradient).
    fn consistency_targets(&self, b: &StepInputs<'_>, target: &mut [f32]) -> anyhow::Result<()> {
        let dev = Device::Cpu;
        let bsz = b.times.t.len();
        let (n_fm, n_ct) = (b.n_fm, bsz - b.n_fm);
        let (t, dt, t2) = (&b.times.t, &b.times.dt, &b.times.t2);
        let xt2 = interpolate(b.x0, b.x1, t2, n_fm..bsz);
        let cond = self.ema.encode(
            &b.points.narrow(0, n_fm, n_ct)?,
            &b.proprio.narrow(0, n_fm, n_ct)?,
        )?;
        let vbar = self
            .ema
            .velocity(
                &Tensor::from_vec(xt2.clone(), (n_ct, H_PRED, ACTION_DIM), &dev)?,
                &Tensor::from_vec(t2[n_fm..].to_vec(), n_ct, &dev)?,
                &Tensor::from_vec(dt[n_fm..].to_vec(), n_ct, &dev)?,
                &cond,
            )?
            .detach()
            .flatten_all()?
            .to_vec1::<f32>()?;
        for (k, i) in (n_fm..bsz).enumerate() {
            for j in 0..CHUNK {
                let x1_hat = xt2[k * CHUNK + j] + (1.0 - t2[i]) * vbar[k * CHUNK + j];
                target[i * CHUNK + j] = (x1_hat - b.xt[i * CHUNK + j]) / (1.0 - t[i]);
            }
        }
        Ok(())
    }

    /// The online network's loss on the batch: the mean squared error of the flow matching
    /// samples plus that of the consistency samples.
    fn loss(&self, b: &StepInputs<'_>, target: Vec<f32>) -> anyhow::Result<Tensor> {
        let dev = Device::Cpu;
        let bsz = b.times.t.len();
        let (n_fm, n_ct) = (b.n_fm, bsz - b.n_fm);
        let cond = self.model.encode(b.points, b.proprio)?;
        let pred = self.model.velocity(
            &Tensor::from_vec(b.xt.to_vec(), (bsz, H_PRED, ACTION_DIM), &dev)?,
            &Tensor::from_vec(b.times.t.clone(), bsz, &dev)?,
            &Tensor::from_vec(b.times.dt.clone(), bsz, &dev)?,
            &cond,
        )?;
        let target = Tensor::from_vec(target, (bsz, H_PRED, ACTION_DIM), &dev)?;
        let sq = (pred - target)?.sqr()?;
        let mut loss = Tensor::zeros((), candle_core::DType::F32, &dev)?;
        if n_fm > 0 {
            loss = (loss + sq.narrow(0, 0, n_fm)?.mean_all()?)?;
        }
        if n_ct > 0 {
            loss = (loss + sq.narrow(0, n_fm, n_ct)?.mean_all()?)?;
        }
        Ok(loss)
    }

    fn update_ema(&self) -> anyhow::Result<()> {
        let decay = (1.0 - (1.0 + self.step as f64).powf(-0.75)).min(self.config.ema_max_decay);
        for ((_, e), (_, v)) in self
            .ema
            .named_vars()
            .iter()
            .zip(self.model.named_vars().iter())
        {
            e.set(&((e.as_tensor() * decay)? + (v.as_tensor() * (1.0 - decay))?)?)?;
        }
        Ok(())
    }

    /// Trains for the configured epochs over `set`, calling `progress` after every step.
    pub fn train(
        &mut self,
        set: &TrainingSet,
        progress: &mut dyn FnMut(&Progress),
    ) -> anyhow::Result<TrainingSummary> {
        if set.is_empty() {
            anyhow::bail!("no training samples");
        }
        if set.points_per_frame != self.model.config.points_per_frame {
            anyhow::bail!(
                "samples have {} points per frame, the model takes {}",
                set.points_per_frame,
                self.model.config.points_per_frame
            );
        }
        let start = std::time::Instant::now();
        let n = set.len();
        let bs = self.config.batch_size.min(n);
        let per_epoch = n.div_ceil(bs);
        let epochs = self.config.epochs;
        let total = self.step + epochs * per_epoch;
        let mut order: Vec<usize> = (0..n).collect();
        let (mut first, mut last) = (f32::NAN, f32::NAN);
        for epoch in 0..epochs {
            order.shuffle(&mut self.rng);
            let mut sum = 0.0f32;
            for (k, idx) in order.chunks(bs).enumerate() {
                let lr = self.learning_rate(total);
                let loss = self.train_step(set, idx, lr)?;
                sum += loss;
                progress(&Progress {
                    step: self.step,
                    total_steps: total,
                    epoch,
                    epochs,
                    loss,
                    epoch_loss: sum / (k + 1) as f32,
                });
            }
            last = sum / per_epoch as f32;
            if epoch == 0 {
                first = last;
            }
        }
        Ok(TrainingSummary {
            samples: n,
            epochs,
            steps: epochs * per_epoch,
            first_epoch_loss: first,
            last_epoch_loss: last,
            wall_s: start.elapsed().as_secs_f64(),
        })
    }
}

/// Appends `src` to `dst` with Gaussian noise of standard deviation `std` on every value; with
/// `std` 0 it appends `src` as it is and draws nothing, so a configuration without the jitter
/// trains exactly as one written before it existed.
fn extend_jittered(dst: &mut Vec<f32>, src: &[f32], std: f32, rng: &mut StdRng) {
    if std > 0.0 {
        dst.extend(src.iter().map(|v| {
            let n: f32 = StandardNormal.sample(rng);
            v + std * n
        }));
    } else {
        dst.extend_from_slice(src);
    }
}

/// Progress as a line now and then, for a run whose progress bar is not drawn (standard error
/// not a terminal: a log file, a service, a job in the background).
#[derive(Debug)]
pub struct EpochLog {
    every: usize,
    next: usize,
    start: std::time::Instant,
}

impl EpochLog {
    /// A line at the start of every `every`-th epoch and one at the last step.
    pub fn new(every: usize) -> Self {
        Self {
            every: every.max(1),
            next: 0,
            start: std::time::Instant::now(),
        }
    }

    /// The line to print after the step `p` reports, if it is due.
    pub fn line(&mut self, p: &Progress) -> Option<String> {
        let last = p.step >= p.total_steps;
        if p.epoch < self.next && !last {
            return None;
        }
        self.next = (p.epoch / self.every + 1) * self.every;
        let elapsed = self.start.elapsed().as_secs_f64();
        let left = elapsed * (p.total_steps.saturating_sub(p.step)) as f64 / p.step.max(1) as f64;
        Some(format!(
            "epoch {}/{}  step {}/{}  loss {:.4}  {:.0} s elapsed, about {:.0} s left",
            p.epoch + 1,
            p.epochs,
            p.step,
            p.total_steps,
            p.loss,
            elapsed,
            left
        ))
    }
}

#[cfg(test)]
mod epoch_log_tests {
    use super::{EpochLog, Progress};

    #[test]
    fn a_line_every_nth_epoch_and_at_the_end() {
        let mut log = EpochLog::new(10);
        let mut lines = Vec::new();
        for step in 1..=250 {
            let p = Progress {
                step,
                total_steps: 250,
                epoch: (step - 1) / 5,
                epochs: 50,
                loss: 0.5,
                epoch_loss: 0.5,
            };
            if let Some(l) = log.line(&p) {
                lines.push(l);
            }
        }
        let epochs: Vec<&str> = lines
            .iter()
            .map(|l| l.split_whitespace().nth(1).unwrap())
            .collect();
        assert_eq!(
            epochs,
            ["1/50", "11/50", "21/50", "31/50", "41/50", "50/50"]
        );
        assert!(lines[5].contains("step 250/250"), "{}", lines[5]);
    }
}
