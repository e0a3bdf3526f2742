//! The protocol as data: the policies compared, the conditions evaluated, and the seeds every
//! random draw follows from. Nothing here runs a rollout.
//!
//! Seeds: one protocol seed `s` gives
//! - the ID-30 evaluation: trial `t` at cell `c` uses `trial_seed(s, c, t)` (as `eval-grid`);
//! - the selection of the hard conditions: the same grid on the selection seed
//!   [`selection_seed`], so the base score reported at a hard cell is not the one it was
//!   selected on;
//! - the OOD candidates, the corrected rollouts, the anchors' placements and the trainers'
//!   seeds: streams of `sub_seed(s, …)` apart from all of the above.

use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};
use sim_eval::evaluation::grid::trial_seed;
use sim_eval::sim_world::sub_seed;
use tabletop::task::{Placement, TaskGeometry, TaskKind, grid_placements, ood_placement};
use tabletop::teacher::TeacherConfig;

/// The policies the paper compares (Fig. 5, Tables II and IV).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Variant {
    /// The base policy, trained on 8 demonstrations.
    Base,
    /// FlowCorrect: LoRA flow edit and gate, on the corrections and the anchor rollouts.
    Fc,
    /// FlowCorrect without the gate (the edit applies everywhere).
    FcNoGate,
    /// FlowCorrect without the anchor rollouts.
    FcNoRollouts,
    /// The whole base policy retrained on the corrections and the anchor rollouts.
    Rt,
    /// Retrained on the corrections alone.
    RtNoRollouts,
}

impl Variant {
    /// All six, in Table IV's order.
    pub const ALL: [Variant; 6] = [
        Variant::Base,
        Variant::Fc,
        Variant::FcNoGate,
        Variant::FcNoRollouts,
        Variant::Rt,
        Variant::RtNoRollouts,
    ];

    /// The name in tables and file names.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Base => "Base",
            Variant::Fc => "FC",
            Variant::FcNoGate => "FC w/o gate",
            Variant::FcNoRollouts => "FC w/o rollouts",
            Variant::Rt => "RT",
            Variant::RtNoRollouts => "RT w/o rollouts",
        }
    }

    /// A name without spaces, for folders and cache files.
    pub fn slug(self) -> &'static str {
        match self {
            Variant::Base => "base",
            Variant::Fc => "fc",
            Variant::FcNoGate => "fc-no-gate",
            Variant::FcNoRollouts => "fc-no-rollouts",
            Variant::Rt => "rt",
            Variant::RtNoRollouts => "rt-no-rollouts",
        }
    }

    /// Whether the variant is an adapter over the base policy (else a policy package of its own).
    pub fn is_adapter(self) -> bool {
        matches!(
            self,
            Variant::Fc | Variant::FcNoGate | Variant::FcNoRollouts
        )
    }
}

/// Which of the four corrected conditions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ConditionKind {
    /// One of the three lowest ID cells on the selection seed (1–3).
    IdHard(u8),
    /// The OOD condition: a placement 3–5 cm outside the workspace, or (pouring) a shorter cup.
    OodHard,
}

/// A hard condition: where the object starts and with which geometry.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    /// Which condition.
    pub kind: ConditionKind,
    /// The object's start (x, y), m.
    pub xy: [f64; 2],
    /// The grid cell (ID-hard) or `None` (OOD).
    pub cell: Option<usize>,
    /// Pouring's OOD condition: the shorter grasped cup.
    pub short_cup: bool,
    /// The index whose trial seeds evaluate it: the cell for ID-hard, [`OOD_SEED_CELL`] for OOD.
    pub seed_cell: usize,
}

/// The paper's geometry of `task`, with pouring's shorter cup when `short_cup`.
pub fn task_geometry(task: TaskKind, short_cup: bool) -> TaskGeometry {
    let g = TaskGeometry::paper(task);
    if short_cup { g.with_short_cup() } else { g }
}

/// The cell index whose trial seeds evaluate the OOD condition (beyond the grid's 0–29).
pub const OOD_SEED_CELL: usize = 40;

impl Condition {
    /// The column name in Table II.
    pub fn name(&self) -> String {
        match self.kind {
            ConditionKind::IdHard(i) => format!("ID-hard{i}"),
            ConditionKind::OodHard => "OOD-hard".to_string(),
        }
    }

    /// The placement.
    pub fn placement(&self) -> Placement {
        Placement::at(self.xy[0], self.xy[1])
    }

    /// The task's geometry under this condition.
    pub fn geometry(&self, task: TaskKind) -> TaskGeometry {
        task_geometry(task, self.short_cup)
    }
}

/// The protocol's sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// The protocol seed.
    pub seed: u64,
    /// Trials per cell and per condition.
    pub trials: usize,
    /// The ID cells evaluated (indices into the 6 × 5 grid; all 30 unless `--quick`).
    pub cells: Vec<usize>,
    /// Corrected rollouts per hard condition (the paper's 10).
    pub corrections: usize,
    /// Uncorrected successful anchor rollouts per hard condition (the paper's 5).
    pub anchors: usize,
    /// OOD placements tried on the selection seed; the lowest is OOD-hard.
    pub ood_candidates: usize,
    /// FlowCorrect's stage-1 and gate epochs (`None`: the trainer's defaults).
    pub fc_epochs: Option<(usize, usize)>,
    /// Retraining epochs (the paper's 500).
    pub rt_epochs: usize,
    /// Whether the scripted teacher also works the controller's gripper trigger
    /// ([`TeacherConfig::use_trigger`]); runs cached before the option read as `false`.
    #[serde(default)]
    pub trigger: bool,
}

impl Settings {
    /// The scripted teacher of the collect stage.
    pub fn teacher(&self) -> TeacherConfig {
        TeacherConfig {
            use_trigger: self.trigger,
            ..TeacherConfig::default()
        }
    }

    /// The paper's protocol: 30 cells, 10 trials, 10 corrections and 5 anchors per condition,
    /// RT for `rt_epochs`.
    pub fn paper(seed: u64, trials: usize, rt_epochs: usize) -> Self {
        Self {
            seed,
            trials,
            cells: (0..30).collect(),
            corrections: 10,
            anchors: 5,
            ood_candidates: 4,
            fc_epochs: None,
            rt_epochs,
            trigger: false,
        }
    }

    /// The smoke run (`--quick`): 3 cells, 2 trials, 2 corrections and 1 anchor per condition,
    /// 2 OOD candidates, short training.
    pub fn quick(seed: u64) -> Self {
        Self {
            seed,
            trials: 2,
            cells: vec![3, 9, 15],
            corrections: 2,
            anchors: 1,
            ood_candidates: 2,
            fc_epochs: Some((10, 20)),
            rt_epochs: 2,
            trigger: false,
        }
    }
}

/// The seed of the grid that selects the hard cells (never the reported one).
pub fn selection_seed(seed: u64) -> u64 {
    sub_seed(seed, 0x005E_1EC7)
}

/// The world seed of trial `trial` of `condition` in the reported evaluation.
pub fn eval_trial_seed(seed: u64, condition: &Condition, trial: usize) -> u64 {
    trial_seed(seed, condition.seed_cell, trial)
}

/// The world seed of corrected rollout `k` of condition `index` (0–3).
pub fn correction_seed(seed: u64, index: usize, k: usize) -> u64 {
    sub_seed(seed, 0xC0_0000 + (index as u64) * 1_000 + k as u64)
}

/// The random generator of anchor placements and world seeds for condition `index`.
pub fn anchor_rng(seed: u64, index: usize) -> StdRng {
    StdRng::seed_from_u64(sub_seed(seed, 0xA0_0000 + index as u64))
}

/// The trainers' seed for task `task` (the same for every variant, so the variants differ
/// only by what they leave out).
pub fn trainer_seed(seed: u64, task: TaskKind) -> u64 {
    sub_seed(seed, 0x7A_0000 + task as u64) % (1 << 31)
}

/// The OOD candidates of `task`: placements 3–5 cm outside the workspace (pouring: the grid's
/// centre cell with the shorter cup, the paper's OOD condition there, as a single candidate).
pub fn ood_candidates(seed: u64, task: TaskKind, count: usize) -> Vec<Condition> {
    if task == TaskKind::Pouring {
        let p = grid_placements()[12];
        return vec![Condition {
            kind: ConditionKind::OodHard,
            xy: [p.xy.x, p.xy.y],
            cell: None,
            short_cup: true,
            seed_cell: OOD_SEED_CELL,
        }];
    }
    let mut rng = StdRng::seed_from_u64(sub_seed(seed, 0x00D_0000 + task as u64));
    (0..count)
        .map(|_| {
            let p = ood_placement(&mut rng);
            Condition {
                kind: ConditionKind::OodHard,
                xy: [p.xy.x, p.xy.y],
                cell: None,
                short_cup: false,
                seed_cell: OOD_SEED_CELL,
            }
        })
        .collect()
}

/// The three ID-hard cells: the lowest of `successes` (cell, successes on the selection
/// seed), ties to the lower index.
pub fn hard_cells(successes: &[(usize, usize)]) -> Vec<usize> {
    let mut v = successes.to_vec();
    v.sort_by_key(|&(cell, s)| (s, cell));
    v.into_iter().take(3).map(|(c, _)| c).collect()
}

/// The ID-hard condition at grid cell `cell`, number `i` (1–3).
pub fn id_hard(i: u8, cell: usize) -> Condition {
    let p = grid_placements()[cell];
    Condition {
        kind: ConditionKind::IdHard(i),
        xy: [p.xy.x, p.xy.y],
        cell: Some(cell),
        short_cup: false,
        seed_cell: cell,
    }
}

/// A Wilson score interval (95 %) for `k` successes in `n` trials, as fractions.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_964_f64;
    let n_f = n as f64;
    let p = k as f64 / n_f;
    let d = 1.0 + z * z / n_f;
    let c = p + z * z / (2.0 * n_f);
    let h = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt();
    (((c - h) / d).max(0.0), ((c + h) / d).min(1.0))
}
