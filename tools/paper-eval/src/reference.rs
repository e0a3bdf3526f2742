//! The paper's published figures (FlowCorrect, §V), to print beside ours: Fig. 5 (ID-30
//! success per task), Table II (the hard conditions, x/10), Table III (training resources on
//! one RTX 4090) and Table IV (the ablations, averaged over the four tasks).

use crate::protocol::Variant;
use tabletop::task::TaskKind;

/// Fig. 5: ID-30 success rate of Base, FC and RT for `task` (fractions).
pub fn fig5(task: TaskKind) -> [f64; 3] {
    match task {
        TaskKind::PickPlace => [0.5333, 0.6000, 0.6667],
        TaskKind::Pouring => [0.6333, 0.9000, 0.7667],
        TaskKind::CupUpright => [0.5333, 0.7333, 0.7000],
        TaskKind::Insertion => [0.3000, 0.3667, 0.1667],
    }
}

/// Fig. 5's average bars (Base, FC, RT).
pub const FIG5_AVERAGE: [f64; 3] = [0.5000, 0.6500, 0.5750];

/// Table II: successes out of 10 at ID-hard1–3 and OOD-hard for Base, FC or RT (`None` for the
/// ablations, which the paper reports only as averages).
pub fn table2(task: TaskKind, variant: Variant) -> Option<[u32; 4]> {
    use TaskKind::*;
    use Variant::*;
    Some(match (task, variant) {
        (PickPlace, Base) => [0, 0, 0, 0],
        (PickPlace, Fc) => [3, 10, 9, 10],
        (PickPlace, Rt) => [10, 10, 10, 10],
        (Pouring, Base) => [4, 0, 0, 0],
        (Pouring, Fc) => [10, 10, 10, 2],
        (Pouring, Rt) => [10, 10, 10, 10],
        (CupUpright, Base) => [0, 0, 0, 0],
        (CupUpright, Fc) => [10, 9, 10, 9],
        (CupUpright, Rt) => [10, 8, 8, 9],
        (Insertion, Base) => [0, 0, 0, 0],
        (Insertion, Fc) => [10, 2, 10, 10],
        (Insertion, Rt) => [8, 8, 7, 9],
        _ => return None,
    })
}

/// One row of Table III: mean ± standard deviation of GPU memory (GB) and runtime (min).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resources {
    /// GPU memory, GB: mean and standard deviation.
    pub memory_gb: (f64, f64),
    /// Runtime, minutes: mean and standard deviation.
    pub runtime_min: (f64, f64),
}

/// Table III for Base, FC and RT (`None` otherwise).
pub fn table3(variant: Variant) -> Option<Resources> {
    let r = |m: (f64, f64), t: (f64, f64)| Resources {
        memory_gb: m,
        runtime_min: t,
    };
    match variant {
        Variant::Base => Some(r((18.84, 0.24), (80.86, 10.01))),
        Variant::Fc => Some(r((4.35, 0.15), (30.24, 5.45))),
        Variant::Rt => Some(r((19.23, 0.25), (52.93, 10.96))),
        _ => None,
    }
}

/// Table IV: ID-30, ID-hard and OOD-hard success averaged over the tasks, percent.
pub fn table4(variant: Variant) -> [f64; 3] {
    match variant {
        Variant::Base => [49.76, 3.33, 0.00],
        Variant::Fc => [65.00, 85.83, 77.50],
        Variant::FcNoGate => [54.17, 69.17, 75.00],
        Variant::FcNoRollouts => [55.84, 80.00, 87.50],
        Variant::Rt => [57.50, 90.83, 95.00],
        Variant::RtNoRollouts => [36.67, 90.83, 87.50],
    }
}
