//! Seam guidance: a new chunk's rows pinned towards the chunk it follows, inside the flow
//! integration, so that two chunks agree where they meet.
//!
//! The policy predicts H rows 0.1 s apart; a new chunk's first rows lie in time the previous
//! chunk already covers (the rows before its first executed one, and the overlap rows after
//! it). Sampled independently, the two chunks disagree there — by 46–116 mm at the seams of a
//! failing pick-and-place rollout — and the robot's target jumps or, blended, lags. Seam
//! guidance is inpainting on the rectified flow `x_t = t·x₁ + (1 − t)·x₀`: after each Euler step
//! that reaches flow time `t`, row `i` is moved a fraction `wᵢ` of the way to where the path
//! from its own noise to the guide row `yᵢ` is at `t`:
//!
//! `xᵢ ← (1 − wᵢ)·xᵢ + wᵢ·(t·yᵢ + (1 − t)·x₀ᵢ)`
//!
//! A row with `w = 1` ends at its guide exactly; `w = 0` leaves it free. Every other row sees
//! the guided ones through the trunk's attention at every step, so it is sampled as their
//! continuation. The inference process, its replay and the trainer's stage 1 all call
//! [`pin_rows`], so a recorded chunk re-runs exactly and the adapter is trained on the
//! integration it runs under.

use crate::runner::ChunkMatrix;
use shm_types::dims::{ACTION_DIM, H_PRED};

/// Guide rows in normalised policy space and the weight pinning each row of the new chunk to
/// its guide (0: free).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamGuide {
    /// The guide, row for row of the new chunk.
    pub rows: ChunkMatrix,
    /// Pinning weight per row, each in `[0, 1]`.
    pub weights: [f32; H_PRED],
}

impl SeamGuide {
    /// No guidance: every weight 0.
    pub const NONE: Self = Self {
        rows: [[0.0; ACTION_DIM]; H_PRED],
        weights: [0.0; H_PRED],
    };

    /// Whether any row is pinned.
    pub fn is_active(&self) -> bool {
        self.weights.iter().any(|w| *w > 0.0)
    }

    /// Checks that the weights are in `[0, 1]` and every pinned row is finite.
    pub fn check(&self) -> Result<(), String> {
        for (i, (w, row)) in self.weights.iter().zip(self.rows.iter()).enumerate() {
            if !(0.0..=1.0).contains(w) {
                return Err(format!("seam guide weight {i} is {w}, not in [0, 1]"));
            }
            if *w > 0.0 && !row.iter().all(|v| v.is_finite()) {
                return Err(format!("seam guide row {i} is not finite"));
            }
        }
        Ok(())
    }
}

/// The guidance step after an Euler step that reached flow time `t`, on row-major `H × A`
/// slices: `x` the state, `x0` its starting noise, `rows` the guide, `weights` one per row.
/// Rows whose weight is 0 are not touched.
pub fn pin_rows(x: &mut [f32], x0: &[f32], rows: &[f32], weights: &[f32], t: f32) {
    let a = ACTION_DIM;
    debug_assert!(x.len() == weights.len() * a && x0.len() == x.len() && rows.len() == x.len());
    for (i, &w) in weights.iter().enumerate() {
        if w <= 0.0 {
            continue;
        }
        let span = i * a..(i + 1) * a;
        for ((xv, &n), &y) in x[span.clone()]
            .iter_mut()
            .zip(&x0[span.clone()])
            .zip(&rows[span])
        {
            let on_path = t * y + (1.0 - t) * n;
            *xv = (1.0 - w) * *xv + w * on_path;
        }
    }
}

/// [`pin_rows`] on one chunk's matrices.
pub fn pin_chunk(x: &mut ChunkMatrix, x0: &ChunkMatrix, guide: &SeamGuide, t: f32) {
    pin_rows(
        x.as_flattened_mut(),
        x0.as_flattened(),
        guide.rows.as_flattened(),
        &guide.weights,
        t,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fully_pinned_row_ends_at_its_guide_and_a_free_row_is_untouched() {
        let mut x = [[0.5f32; ACTION_DIM]; H_PRED];
        let x0 = [[-1.0f32; ACTION_DIM]; H_PRED];
        let mut g = SeamGuide::NONE;
        g.rows[0] = [2.0; ACTION_DIM];
        g.weights[0] = 1.0;
        g.rows[1] = [2.0; ACTION_DIM];
        g.weights[1] = 0.5;
        pin_chunk(&mut x, &x0, &g, 1.0);
        assert_eq!(x[0], [2.0; ACTION_DIM]);
        assert_eq!(x[1], [1.25; ACTION_DIM]);
        assert_eq!(x[2], [0.5; ACTION_DIM]);
        // Half way along the flow the pinned row is half way from its noise to its guide.
        let mut x = [[0.5f32; ACTION_DIM]; H_PRED];
        pin_chunk(&mut x, &x0, &g, 0.5);
        assert_eq!(x[0], [0.5; ACTION_DIM]);
    }

    #[test]
    fn check_refuses_weights_out_of_range_and_non_finite_pinned_rows() {
        let mut g = SeamGuide::NONE;
        assert!(g.check().is_ok() && !g.is_active());
        g.weights[3] = 1.5;
        assert!(g.check().unwrap_err().contains("weight 3"));
        g.weights[3] = 1.0;
        g.rows[3][2] = f32::NAN;
        assert!(g.check().unwrap_err().contains("row 3"));
        g.weights[3] = 0.0;
        assert!(g.check().is_ok());
    }
}
