//! How far a rollout's command strayed from the *way* its corrected target went, timing aside.
//!
//! The command's distance from the target at the same instant (rt-loop's
//! `max_deviation_m`) mixes two things: the command trailing the target along its path (the
//! policy asks for speeds the envelope does not allow, so the trajectory generator lags) and
//! the command leaving that path (cutting a corner the target turned while the command was
//! behind it, or a seam where the next chunk planned another way). This module measures the
//! second: for each recorded step, the distance from the commanded position to the nearest
//! point of the polyline through the target's recorded positions (the rollout's start, then
//! each step's `a_corr`) over the [`LOOKBACK_STEPS`] steps before it, and how far back along
//! the polyline that point lies (how long ago the target was there; reported as the median
//! over the rollout's steps, since a step that strays finds its nearest point anywhere in the
//! lookback and its maximum would say more about the lookback than about the lag).

use shm_types::episode::{StepRecord, Vec10};

/// How far back along the target's way the command's nearest point is sought, recorded steps
/// (10 Hz): 2 s, longer than the command ever trails the target at the envelope's speed.
pub const LOOKBACK_STEPS: usize = 20;

/// A rollout's command against the way its target went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathFollowing {
    /// Largest distance from the command to the target's way, m.
    pub off_path_m: f64,
    /// Median over the steps of how long ago the target was where the command is, s.
    pub trailing_s: f64,
}

/// Distance from `p` to the segment `a`–`b` and where along it the nearest point lies (0 … 1).
fn to_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> (f64, f64) {
    let d: [f64; 3] = std::array::from_fn(|i| b[i] - a[i]);
    let len2: f64 = d.iter().map(|v| v * v).sum();
    let t = if len2 > 0.0 {
        let along: f64 = (0..3).map(|i| (p[i] - a[i]) * d[i]).sum();
        (along / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let dist2: f64 = (0..3).map(|i| (p[i] - (a[i] + t * d[i])).powi(2)).sum();
    (dist2.sqrt(), t)
}

fn position(v: &Vec10) -> [f64; 3] {
    [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]
}

/// The command of `steps` (a rollout's recorded steps, in order) against its target's way;
/// `None` when fewer than two steps carry a target. The way starts at the first step's
/// command (the robot's start) and runs through every step's `a_corr`.
pub fn path_following(steps: &[StepRecord], period_s: f64) -> Option<PathFollowing> {
    let steps: Vec<&StepRecord> = steps.iter().filter(|s| s.a_corr.is_some()).collect();
    if steps.len() < 2 {
        return None;
    }
    let way: Vec<[f64; 3]> = std::iter::once(position(&steps[0].executed))
        .chain(steps.iter().filter_map(|s| s.a_corr.as_ref().map(position)))
        .collect();
    let mut out = PathFollowing::default();
    let mut backs = Vec::with_capacity(steps.len());
    for (i, s) in steps.iter().enumerate().skip(1) {
        let command = position(&s.executed);
        // The target's way up to this step's target (way[i + 1]), back LOOKBACK_STEPS.
        let (dist, back) = (i.saturating_sub(LOOKBACK_STEPS)..=i)
            .map(|j| {
                let (d, t) = to_segment(command, way[j], way[j + 1]);
                (d, (i + 1) as f64 - (j as f64 + t))
            })
            .fold(
                (f64::INFINITY, 0.0),
                |best, c| if c.0 < best.0 { c } else { best },
            );
        out.off_path_m = out.off_path_m.max(dist);
        backs.push(back * period_s);
    }
    backs.sort_by(f64::total_cmp);
    out.trailing_s = backs[backs.len() / 2];
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(command: [f64; 3], target: [f64; 3]) -> StepRecord {
        let v =
            |p: [f64; 3]| -> Vec10 { std::array::from_fn(|i| p.get(i).map_or(0.0, |&x| x as f32)) };
        StepRecord {
            stamp_ns: 0,
            executed: v(command),
            a_base: Some(v(target)),
            offset: None,
            offset_gripper: None,
            a_corr: Some(v(target)),
            mask: false,
            chunk_seq: 1,
            index_in_chunk: 0,
            measured: None,
            control: None,
        }
    }

    #[test]
    fn a_command_trailing_on_the_targets_line_is_on_its_way() {
        // The target runs along x at 40 mm a step, the command at 10 mm: it falls behind by
        // 30 mm a step, but never leaves the line.
        let steps: Vec<StepRecord> = (0..10)
            .map(|k| {
                step(
                    [0.01 * k as f64, 0.0, 0.0],
                    [0.04 * (k + 1) as f64, 0.0, 0.0],
                )
            })
            .collect();
        let f = path_following(&steps, 0.1).expect("a way");
        assert!(f.off_path_m < 1e-7, "{f:?}");
        // At step i the command (10·i mm) is where the target was 1 + 0.75·i steps before
        // its 40·(i + 1) mm; over steps 1–9 the median is step 5's 4.75 steps.
        assert!((f.trailing_s - 0.475).abs() < 1e-5, "{f:?}");
    }

    #[test]
    fn a_command_cutting_a_corner_is_off_the_way_by_the_cut() {
        // The target goes 100 mm along x, then turns along y; the command heads straight for
        // the target's turned position, 20 mm inside the corner.
        let steps = vec![
            step([0.0, 0.0, 0.0], [0.1, 0.0, 0.0]),
            step([0.05, 0.0, 0.0], [0.1, 0.1, 0.0]),
            step([0.08, 0.02, 0.0], [0.1, 0.2, 0.0]),
        ];
        let f = path_following(&steps, 0.1).expect("a way");
        assert!((f.off_path_m - 0.02).abs() < 1e-7, "{f:?}");
    }

    #[test]
    fn fewer_than_two_targets_give_no_figure() {
        assert_eq!(path_following(&[], 0.1), None);
        assert_eq!(
            path_following(&[step([0.0; 3], [0.1, 0.0, 0.0])], 0.1),
            None
        );
    }
}
