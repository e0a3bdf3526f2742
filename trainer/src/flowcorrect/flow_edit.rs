//! Stage 1, the flow edit (paper §IV-D): only the head's LoRA factors learn. For each sample the
//! N-step Euler ODE is re-run from its logged x0 with the current adapter; at step n the target
//! velocity is `v*_n = (a_corr − x_n) / ((N − n)/N)`, the weight `w_n = (n + 1)/N`, and the loss
//! `(1/N) Σ_n w_n ‖f_{θ+Δθ}(x_n) − v*_n‖²` (averaged over the H timesteps and the samples).
//! Anchor samples use `a_corr = a_base`, which pulls the adapted field back to the base field
//! where no correction was given. Hidden states come from the frozen trunk; gradients flow
//! through the head only.

use super::adam::{Adam, AdamConfig};
use super::head::{backward, forward, tokens};
use super::lora::{HeadMats, Lora, LoraGrads};
use super::trunk::Trunk;
use faer::Mat;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;

/// One training sample in the policy's normalised space, conditioned by the frozen encoder.
#[derive(Clone, Debug, PartialEq)]
pub struct EditSample {
    /// Condition tokens `f32[T][D_c]`, row-major.
    pub cond: Vec<f32>,
    /// Logged ODE start x0, `f32[H][A]`.
    pub x0: Vec<f32>,
    /// Where the ODE must end: a_corr for corrections, a_base for anchors, `f32[H][A]`.
    pub target: Vec<f32>,
    /// Per-timestep correction mask m_t.
    pub mask: Vec<bool>,
    /// Whether this is an anchor sample (from an uncorrected successful rollout).
    pub anchor: bool,
    /// The seam guide the chunk was sampled under, `f32[H][A]` (empty: sampled freely).
    pub guide: Vec<f32>,
    /// The guide's weight per row, `f32[H]` (empty: sampled freely).
    pub guide_weights: Vec<f32>,
}

impl EditSample {
    /// Gate label y: 1 when any step of the window was corrected.
    pub fn gate_label(&self) -> bool {
        !self.anchor && self.mask.iter().any(|m| *m)
    }
}

/// The seam guides of a batch, row-major over its samples (weight 0 for every row of a sample
/// sampled freely), applied after each Euler step as the inference process does
/// ([`policy::seam_guide::pin_rows`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchGuide {
    rows: Vec<f32>,
    weights: Vec<f32>,
}

impl BatchGuide {
    /// No guidance.
    pub fn none() -> Self {
        Self::default()
    }

    /// The guides of `batch` (`horizon` rows of `a` values each); none when no sample has one.
    pub fn of(batch: &[&EditSample], horizon: usize, a: usize) -> Self {
        if batch.iter().all(|s| s.guide_weights.is_empty()) {
            return Self::none();
        }
        let mut g = Self {
            rows: Vec::with_capacity(batch.len() * horizon * a),
            weights: Vec::with_capacity(batch.len() * horizon),
        };
        for s in batch {
            if s.guide_weights.is_empty() {
                g.rows.extend(std::iter::repeat_n(0.0, horizon * a));
                g.weights.extend(std::iter::repeat_n(0.0, horizon));
            } else {
                g.rows.extend_from_slice(&s.guide);
                g.weights.extend_from_slice(&s.guide_weights);
            }
        }
        g
    }

    /// Pins the guided rows of the batch state `x` (started at `x0`) at flow time `t`.
    fn pin(&self, x: &mut [f32], x0: &[f32], t: f32) {
        if !self.weights.is_empty() {
            policy::seam_guide::pin_rows(x, x0, &self.rows, &self.weights, t);
        }
    }

    /// How much of batch row `row` the head still decides (1 − its weight).
    fn free(&self, row: usize) -> f64 {
        self.weights.get(row).map_or(1.0, |w| 1.0 - f64::from(*w))
    }
}

/// Flow time after Euler step `n` of `ode_steps`, computed as the runner does.
fn time_after(n: usize, ode_steps: usize) -> f32 {
    (n + 1) as f32 * (1.0 / ode_steps as f32)
}

/// Stage 1 settings, as [`FlowCorrectConfig::training`] derives them from the configuration
/// (where their defaults live).
///
/// [`FlowCorrectConfig::training`]: super::config::FlowCorrectConfig::training
#[derive(Clone, Debug, PartialEq)]
pub struct FlowEditConfig {
    /// LoRA rank r.
    pub rank: usize,
    /// LoRA scale s.
    pub scale: f64,
    /// Number of Euler steps N (the policy's).
    pub ode_steps: usize,
    /// Passes over the data.
    pub epochs: usize,
    /// Samples per Adam step (0: all).
    pub batch_size: usize,
    /// Adam settings.
    pub adam: AdamConfig,
    /// Loss weight of anchor samples relative to corrections (0 turns anchors off).
    pub anchor_weight: f64,
    /// Shuffling and initialisation seed.
    pub seed: u64,
}

/// What a stage 1 run did.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowEditReport {
    /// Mean loss of each epoch.
    pub epoch_loss: Vec<f64>,
    /// Adam steps taken.
    pub steps: u32,
}

fn check_samples(samples: &[EditSample], head: &HeadMats) -> anyhow::Result<(usize, usize)> {
    let first = samples
        .first()
        .ok_or_else(|| anyhow::anyhow!("no training samples"))?;
    let a = head.out();
    anyhow::ensure!(
        first.x0.len() % a == 0 && !first.x0.is_empty(),
        "x0 must be H×{a}"
    );
    let horizon = first.x0.len() / a;
    let cond_len = first.cond.len();
    for (i, s) in samples.iter().enumerate() {
        anyhow::ensure!(
            s.x0.len() == horizon * a && s.target.len() == horizon * a && s.mask.len() == horizon,
            "sample {i}: x0/target/mask must be {horizon}×{a} / {horizon}×{a} / {horizon}"
        );
        anyhow::ensure!(
            (s.guide.is_empty() && s.guide_weights.is_empty())
                || (s.guide.len() == horizon * a
                    && s.guide_weights.len() == horizon
                    && s.guide.iter().all(|v| v.is_finite())
                    && s.guide_weights.iter().all(|w| (0.0..=1.0).contains(w))),
            "sample {i}: the seam guide must be empty or {horizon}×{a} finite rows with \
             {horizon} weights in [0, 1]"
        );
        anyhow::ensure!(
            s.cond.len() == cond_len,
            "sample {i}: cond has {} values, sample 0 has {cond_len}",
            s.cond.len()
        );
        let finite =
            s.x0.iter()
                .chain(&s.target)
                .chain(&s.cond)
                .all(|v| v.is_finite());
        anyhow::ensure!(finite, "sample {i}: NaN or infinity in x0, target or cond");
    }
    Ok((horizon, cond_len))
}

/// Runs the N-step ODE for a batch from `x0` with the head (adapted when `lora` is given),
/// pinned by `guide` after each step, and returns the end points `f32[B][H][A]`.
#[allow(clippy::too_many_arguments)]
pub fn integrate(
    trunk: &mut dyn Trunk,
    head: &HeadMats,
    lora: Option<&Lora>,
    x0: &[f32],
    cond: &[f32],
    batch: usize,
    ode_steps: usize,
    guide: &BatchGuide,
) -> anyhow::Result<Vec<f32>> {
    let mut x = x0.to_vec();
    let dt = 1.0 / ode_steps as f32;
    for n in 0..ode_steps {
        let hidden = trunk.hidden(&x, n as f32 * dt, dt, cond, batch)?;
        let (v, _) = forward(head, lora, &tokens(&hidden, trunk.hidden_dim()));
        for (k, xk) in x.iter_mut().enumerate() {
            let (row, col) = (k / head.out(), k % head.out());
            *xk += dt * v[(row, col)] as f32;
        }
        guide.pin(&mut x, x0, time_after(n, ode_steps));
    }
    Ok(x)
}

/// One pass over a batch: loss and LoRA gradients (added into `grads`), ODE run with `lora`.
/// `weights` are per-sample loss weights, already normalised to sum 1.
pub fn batch_loss_and_grads(
    trunk: &mut dyn Trunk,
    head: &HeadMats,
    lora: &Lora,
    batch: &[&EditSample],
    weights: &[f64],
    ode_steps: usize,
    grads: &mut LoraGrads,
) -> anyhow::Result<f64> {
    let a = head.out();
    let horizon = batch[0].x0.len() / a;
    let b = batch.len();
    let cond: Vec<f32> = batch.iter().flat_map(|s| s.cond.iter().copied()).collect();
    let mut x: Vec<f32> = batch.iter().flat_map(|s| s.x0.iter().copied()).collect();
    let x0 = x.clone();
    let guide = BatchGuide::of(batch, horizon, a);
    let nf = ode_steps as f64;
    let dt = 1.0 / nf;
    let mut loss = 0.0;
    for n in 0..ode_steps {
        let hidden = trunk.hidden(&x, (n as f64 * dt) as f32, dt as f32, &cond, b)?;
        let (v, cache) = forward(head, Some(lora), &tokens(&hidden, trunk.hidden_dim()));
        let remaining = (nf - n as f64) / nf;
        let w_n = (n as f64 + 1.0) / nf;
        let mut dv = Mat::<f64>::zeros(b * horizon, a);
        for (i, s) in batch.iter().enumerate() {
            let c = weights[i] * w_n / (nf * horizon as f64);
            for t in 0..horizon {
                let row = i * horizon + t;
                // A pinned row's end point is the guide's whatever the head says there.
                let c = c * guide.free(row);
                for j in 0..a {
                    let xn = x[row * a + j] as f64;
                    let target_v = (s.target[t * a + j] as f64 - xn) / remaining;
                    let e = v[(row, j)] - target_v;
                    loss += c * e * e;
                    dv[(row, j)] = 2.0 * c * e;
                }
            }
        }
        backward(head, lora, &cache, &dv, grads);
        for (k, xk) in x.iter_mut().enumerate() {
            *xk += (dt * v[(k / a, k % a)]) as f32;
        }
        guide.pin(&mut x, &x0, time_after(n, ode_steps));
    }
    Ok(loss)
}

/// Trains (or continues training) `lora` on `samples` with the frozen trunk and head.
/// `progress(epoch, loss)` is called after each epoch.
pub fn train_flow_edit(
    trunk: &mut dyn Trunk,
    head: &HeadMats,
    lora: &mut Lora,
    samples: &[EditSample],
    cfg: &FlowEditConfig,
    progress: &mut dyn FnMut(usize, f64),
) -> anyhow::Result<FlowEditReport> {
    check_samples(samples, head)?;
    lora.check(head.d(), head.out())?;
    anyhow::ensure!(
        (1..=shm_types::dims::MAX_ODE_STEPS).contains(&cfg.ode_steps),
        "ode_steps must be 1..=10"
    );
    anyhow::ensure!(
        cfg.anchor_weight >= 0.0 && cfg.anchor_weight.is_finite(),
        "anchor_weight must be ≥ 0"
    );
    let used: Vec<usize> = (0..samples.len())
        .filter(|&i| !samples[i].anchor || cfg.anchor_weight > 0.0)
        .collect();
    anyhow::ensure!(!used.is_empty(), "no samples left to train on");
    let shapes: Vec<(usize, usize)> = lora
        .params()
        .iter()
        .map(|m| (m.nrows(), m.ncols()))
        .collect();
    let mut adam = Adam::new(cfg.adam, &shapes);
    let mut rng = StdRng::seed_from_u64(cfg.seed);
    let bs = if cfg.batch_size == 0 {
        used.len()
    } else {
        cfg.batch_size.min(used.len())
    };
    let mut order = used.clone();
    let mut epoch_loss = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        for chunk in order.chunks(bs) {
            let batch: Vec<&EditSample> = chunk.iter().map(|&i| &samples[i]).collect();
            let raw: Vec<f64> = batch
                .iter()
                .map(|s| if s.anchor { cfg.anchor_weight } else { 1.0 })
                .collect();
            let sum: f64 = raw.iter().sum();
            let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
            let mut grads = LoraGrads::zeros_like(lora);
            let loss = batch_loss_and_grads(
                trunk,
                head,
                lora,
                &batch,
                &weights,
                cfg.ode_steps,
                &mut grads,
            )?;
            anyhow::ensure!(
                loss.is_finite(),
                "stage 1 loss became {loss} at epoch {epoch}"
            );
            total += loss * chunk.len() as f64;
            let mut params = lora.params_mut();
            adam.step(&mut params, &grads.mats());
        }
        let mean = total / order.len() as f64;
        epoch_loss.push(mean);
        progress(epoch, mean);
    }
    anyhow::ensure!(
        lora.is_finite(),
        "LoRA factors diverged (NaN); lower the learning rate"
    );
    Ok(FlowEditReport {
        epoch_loss,
        steps: adam.steps(),
    })
}
