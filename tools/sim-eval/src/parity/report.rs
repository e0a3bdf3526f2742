//! The results of a parity run: trials per cell on both sides, the path comparison of each
//! cell's first pair, the table and `parity.md`.

use serde::Serialize;
use shm_types::episode::Episode;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Distance between the live and the simulated-clock TCP at which their paths count as parted, m.
pub const DIVERGED_M: f64 = 0.01;
/// One trial on one side.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    /// The scene seed.
    pub seed: u64,
    /// Success by the task's rule.
    pub success: bool,
    /// Seconds the rollout ran (simulated or wall).
    pub duration_s: f64,
    /// Chunks rt-loop accepted (simulated) or recorded (live).
    pub chunks: usize,
}

/// One cell, both sides.
#[derive(Clone, Debug, Serialize)]
pub struct CellParity {
    /// Grid index.
    pub cell: usize,
    /// Object position (x, y), m.
    pub xy: [f64; 2],
    /// Simulated-clock trials.
    pub simulated: Vec<Trial>,
    /// Live trials (empty with `--simulated-only`, or where the live run stopped early).
    pub live: Vec<Trial>,
    /// How the first trial's two paths compare (when both sides ran it).
    pub first_pair: Option<PathComparison>,
}

/// Two recorded rollouts compared step by step (10 Hz steps counted from each one's first).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PathComparison {
    /// Steps compared (the shorter recording's).
    pub steps: usize,
    /// The first step at which the measured TCP positions are more than [`DIVERGED_M`] apart
    /// (`None`: never), with its time from the first step, s.
    pub diverged_at: Option<(usize, f64)>,
    /// The largest distance between the two TCP positions over the compared steps, m.
    pub largest_m: f64,
}

/// Compares the measured TCP positions of `a` and `b` step by step.
pub fn compare_paths(a: &Episode, b: &Episode) -> PathComparison {
    let pos = |e: &Episode| -> Vec<[f64; 3]> {
        e.steps
            .iter()
            .map(|s| {
                let m = s.measured.unwrap_or(s.executed);
                [f64::from(m[0]), f64::from(m[1]), f64::from(m[2])]
            })
            .collect()
    };
    let (pa, pb) = (pos(a), pos(b));
    let n = pa.len().min(pb.len());
    let dist: Vec<f64> = (0..n)
        .map(|i| {
            (0..3)
                .map(|k| (pa[i][k] - pb[i][k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let t0 = a.steps.first().map_or(0, |s| s.stamp_ns);
    PathComparison {
        steps: n,
        diverged_at: dist
            .iter()
            .position(|&d| d > DIVERGED_M)
            .map(|i| (i, a.steps[i].stamp_ns.saturating_sub(t0) as f64 * 1e-9)),
        largest_m: dist.iter().copied().fold(0.0, f64::max),
    }
}

impl CellParity {
    /// Successes on the simulated clock.
    pub fn simulated_successes(&self) -> usize {
        self.simulated.iter().filter(|t| t.success).count()
    }

    /// Successes live.
    pub fn live_successes(&self) -> usize {
        self.live.iter().filter(|t| t.success).count()
    }
}

/// The whole comparison.
#[derive(Clone, Debug, Serialize)]
pub struct Parity {
    /// The policy package.
    pub policy: PathBuf,
    /// The adapter package, if any.
    pub adapter: Option<PathBuf>,
    /// Evaluation seed.
    pub seed: u64,
    /// Trials per cell and side.
    pub trials: usize,
    /// Per cell.
    pub cells: Vec<CellParity>,
    /// Wall time of the simulated-clock side, s.
    pub simulated_wall_s: f64,
    /// Wall time of the live side, s.
    pub live_wall_s: f64,
    /// Why the live side stopped before its last trial, if it did.
    pub live_failure: Option<String>,
}

impl Parity {
    /// The table of both rates per cell, their 95 % intervals and the difference.
    pub fn table(&self) -> String {
        let mut t = String::new();
        let _ = writeln!(
            t,
            "| cell | object (x, y) | simulated clock | live | live − simulated |"
        );
        let _ = writeln!(t, "|---|---|---|---|---|");
        for c in &self.cells {
            let (s, l) = (c.simulated_successes(), c.live_successes());
            let _ = writeln!(
                t,
                "| {} | ({:+.3}, {:+.3}) | {} | {} | {} |",
                c.cell,
                c.xy[0],
                c.xy[1],
                rate(s, c.simulated.len()),
                rate(l, c.live.len()),
                if c.live.is_empty() {
                    "—".to_owned()
                } else {
                    format!("{:+}", l as i64 - s as i64)
                }
            );
        }
        t
    }

    /// The largest |live − simulated| successes over the cells that ran on both sides, with
    /// the same number of trials on each.
    pub fn largest_gap(&self) -> Option<usize> {
        self.cells
            .iter()
            .filter(|c| !c.live.is_empty() && c.live.len() == c.simulated.len())
            .map(|c| c.live_successes().abs_diff(c.simulated_successes()))
            .max()
    }
}

/// One line on the first trial's two paths at `cell`.
pub fn path_line(cell: usize, c: &PathComparison) -> String {
    let parted = match c.diverged_at {
        Some((step, t)) => format!(
            "part by more than {:.0} cm at step {step} ({t:.1} s in)",
            DIVERGED_M * 100.0
        ),
        None => format!("stay within {:.0} cm", DIVERGED_M * 100.0),
    };
    format!(
        "Cell {cell}, trial 0: the live and simulated-clock TCP paths {parted}; largest distance \
         {:.1} cm over {} steps.",
        c.largest_m * 100.0,
        c.steps
    )
}

/// `s/n` with its 95 % Wilson interval.
fn rate(s: usize, n: usize) -> String {
    match demo::report::summary::wilson_interval(s, n) {
        Some((lo, hi)) => format!("{s}/{n} ({:.0}–{:.0} %)", 100.0 * lo, 100.0 * hi),
        None => "—".to_owned(),
    }
}

/// `parity.md`: what ran, the table, the largest gap.
pub fn markdown(p: &Parity) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Live against simulated clock\n");
    let _ = writeln!(
        m,
        "Policy `{}`{}, seed {}, {} trials per cell and side.\n",
        p.policy.display(),
        p.adapter
            .as_ref()
            .map(|a| format!(", adapter `{}`", a.display()))
            .unwrap_or_default(),
        p.seed,
        p.trials
    );
    m.push_str(&p.table());
    match p.largest_gap() {
        Some(g) => {
            let _ = writeln!(m, "\nLargest gap in successes per cell: {g}.");
        }
        None => {
            let _ = writeln!(m, "\nNo cell ran on both sides with equal trials.");
        }
    }
    for c in &p.cells {
        if let Some(cmp) = &c.first_pair {
            let _ = writeln!(m, "\n{}", path_line(c.cell, cmp));
        }
    }
    if let Some(why) = &p.live_failure {
        let _ = writeln!(m, "\nThe live side stopped early: {why}");
    }
    let _ = writeln!(
        m,
        "\nWall time: simulated clock {:.0} s, live {:.0} s.",
        p.simulated_wall_s, p.live_wall_s
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trials(successes: usize, n: usize) -> Vec<Trial> {
        (0..n)
            .map(|i| Trial {
                seed: i as u64,
                success: i < successes,
                duration_s: 10.0,
                chunks: 20,
            })
            .collect()
    }

    fn parity(cells: Vec<CellParity>) -> Parity {
        Parity {
            policy: "p".into(),
            adapter: None,
            seed: 1,
            trials: 10,
            cells,
            simulated_wall_s: 1.0,
            live_wall_s: 2.0,
            live_failure: None,
        }
    }

    #[test]
    fn the_gap_is_the_largest_difference_over_cells_run_on_both_sides() {
        let p = parity(vec![
            CellParity {
                cell: 3,
                xy: [0.0375, -0.8],
                simulated: trials(7, 10),
                live: trials(4, 10),
                first_pair: None,
            },
            CellParity {
                cell: 15,
                xy: [-0.075, -0.68],
                simulated: trials(6, 10),
                live: trials(8, 10),
                first_pair: None,
            },
            // Live stopped early here: not compared.
            CellParity {
                cell: 9,
                xy: [0.075, -0.76],
                simulated: trials(0, 10),
                live: trials(3, 3),
                first_pair: None,
            },
        ]);
        assert_eq!(p.largest_gap(), Some(3));
        let t = p.table();
        assert!(
            t.contains("| 3 | (+0.037, -0.800) | 7/10 (40–89 %) | 4/10 (17–69 %) | -3 |"),
            "{t}"
        );
        assert!(t.contains("| +2 |"), "{t}");
        let only_sim = parity(vec![CellParity {
            cell: 3,
            xy: [0.0, 0.0],
            simulated: trials(1, 2),
            live: Vec::new(),
            first_pair: None,
        }]);
        assert_eq!(only_sim.largest_gap(), None);
        assert!(only_sim.table().contains("| — | — |"));
        assert!(markdown(&only_sim).contains("No cell ran on both sides"));
    }
}
