//! Both stages in order, with the paper's ablations (no gate, no anchor rollouts), starting
//! fresh or from an existing adapter's factors.

use super::flow_edit::{EditSample, FlowEditConfig, FlowEditReport, train_flow_edit};
use super::gate::{Gate, GateConfig, GateReport, train_gate};
use super::lora::{HeadMats, Lora};
use super::trunk::Trunk;
use faer::Mat;
use rand::SeedableRng;
use rand::rngs::StdRng;

/// Logit of the always-open gate of the no-gate ablation (α = σ(30) ≈ 1).
pub const OPEN_GATE_LOGIT: f64 = 30.0;

/// The settings [`train_adapter`] runs both stages with, as
/// [`FlowCorrectConfig::training`] derives them from the configuration (where their defaults
/// live).
///
/// [`FlowCorrectConfig::training`]: super::config::FlowCorrectConfig::training
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterTrainingConfig {
    /// Stage 1, the flow edit.
    pub flow_edit: FlowEditConfig,
    /// Stage 2, the gate.
    pub gate: GateConfig,
    /// Train a gate (false: the ablation without one; the exported gate is always open).
    pub use_gate: bool,
    /// Use anchor samples (false: the ablation without anchor rollouts, in both stages).
    pub use_anchors: bool,
    /// Gate threshold at run time (the gate's training accuracy is measured at it).
    pub gate_threshold: f32,
}

/// A trained adapter.
#[derive(Clone, Debug)]
pub struct TrainedAdapter {
    /// LoRA factors of the head's two Linear layers.
    pub lora: Lora,
    /// The gate (always open in the no-gate ablation).
    pub gate: Gate,
    /// Stage 1 report.
    pub flow_edit: FlowEditReport,
    /// Stage 2 report (none in the no-gate ablation).
    pub gate_report: Option<GateReport>,
}

impl TrainedAdapter {
    /// Trainable parameters: LoRA factors plus the gate (when trained).
    pub fn parameter_count(&self) -> usize {
        self.lora.parameter_count()
            + if self.gate_report.is_some() {
                self.gate.parameter_count()
            } else {
                0
            }
    }
}

/// A gate that is always open (the no-gate ablation).
pub fn open_gate(d_cond: usize) -> Gate {
    let mut g = Gate::new(d_cond, &mut StdRng::seed_from_u64(0));
    g.w3 = Mat::zeros(1, g.w3.ncols());
    g.b3[(0, 0)] = OPEN_GATE_LOGIT;
    g
}

/// Runs stage 1 on `samples` (corrections and anchors) and stage 2 on `samples` plus
/// `gate_only` (uncorrected windows of corrected rollouts, gate negatives), continuing from
/// `start` when given. `cond_dim` is the condition token size D_c. `progress(stage, epoch,
/// loss)` reports each epoch.
#[allow(clippy::too_many_arguments)]
pub fn train_adapter(
    trunk: &mut dyn Trunk,
    head: &HeadMats,
    cond_dim: usize,
    samples: &[EditSample],
    gate_only: &[EditSample],
    cfg: &AdapterTrainingConfig,
    start: Option<(Lora, Gate)>,
    progress: &mut dyn FnMut(&str, usize, f64),
) -> anyhow::Result<TrainedAdapter> {
    let mut stage1 = cfg.flow_edit.clone();
    if !cfg.use_anchors {
        stage1.anchor_weight = 0.0;
    }
    let (mut lora, start_gate) = match start {
        Some((l, g)) => {
            anyhow::ensure!(
                l.rank == cfg.flow_edit.rank,
                "the adapter to continue has rank {}, the settings ask for {}",
                l.rank,
                cfg.flow_edit.rank
            );
            (l, Some(g))
        }
        None => {
            let mut rng = StdRng::seed_from_u64(cfg.flow_edit.seed);
            (
                Lora::new(head.d(), head.out(), stage1.rank, stage1.scale, &mut rng),
                None,
            )
        }
    };
    let flow_edit = train_flow_edit(trunk, head, &mut lora, samples, &stage1, &mut |e, l| {
        progress("flow edit", e, l)
    })?;
    let cond_len = samples[0].cond.len();
    anyhow::ensure!(
        cond_dim > 0 && cond_len.is_multiple_of(cond_dim),
        "cond of {cond_len} values is not T×{cond_dim}"
    );
    let gate_data: Vec<(&[f32], bool)> = samples
        .iter()
        .chain(gate_only)
        .filter(|s| cfg.use_anchors || !s.anchor)
        .map(|s| (s.cond.as_slice(), s.gate_label()))
        .collect();
    if !cfg.use_gate {
        return Ok(TrainedAdapter {
            lora,
            gate: open_gate(cond_dim),
            flow_edit,
            gate_report: None,
        });
    }
    let mut gate = match start_gate {
        Some(g) => {
            anyhow::ensure!(
                g.d_cond() == cond_dim,
                "the gate to continue reads D_c = {}, the data has {cond_dim}",
                g.d_cond()
            );
            g
        }
        None => Gate::new(cond_dim, &mut StdRng::seed_from_u64(cfg.gate.seed)),
    };
    let gate_report = train_gate(
        &mut gate,
        &gate_data,
        &cfg.gate,
        cfg.gate_threshold as f64,
        &mut |e, l| progress("gate", e, l),
    )?;
    Ok(TrainedAdapter {
        lora,
        gate,
        flow_edit,
        gate_report: Some(gate_report),
    })
}
