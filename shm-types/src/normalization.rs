//! Per-dimension min/max normalisation to [−1, 1], as ManiFlow fits it on the demonstrations.

/// Ranges below this are treated as constant dimensions: shifted by the min, not scaled (a
/// value at the min maps to 0 and back).
pub const MIN_RANGE: f32 = 1e-4;

/// The narrowest range a fit keeps ([`Normalizer::widened`]), in the data's units (metres,
/// rotation-matrix entries, gripper command). A dimension that barely moves in the
/// demonstrations — a wrist turned about one axis leaves the other rotation entries within
/// 10⁻³ of constant — would otherwise be scaled by thousands, so the robot's ordinary tracking
/// error of a few 10⁻³ lands far outside [−1, 1] and the policy sees inputs it was never trained
/// on. With this floor a dimension is amplified at most 2/0.1 = 20×.
pub const FIT_MIN_RANGE: f32 = 0.1;

/// Per-dimension affine map of `[min, max]` onto `[−1, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalizer<const D: usize> {
    /// Per-dimension minimum seen in the data.
    pub min: [f32; D],
    /// Per-dimension maximum seen in the data.
    pub max: [f32; D],
}

impl<const D: usize> Normalizer<D> {
    /// From explicit bounds; `None` if any bound is non-finite or `max < min`.
    pub fn new(min: [f32; D], max: [f32; D]) -> Option<Self> {
        let ok = (0..D).all(|i| min[i].is_finite() && max[i].is_finite() && max[i] >= min[i]);
        ok.then_some(Self { min, max })
    }

    /// Fitted on rows of data; `None` for no rows or non-finite data.
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f32; D]>) -> Option<Self> {
        let mut min = [f32::INFINITY; D];
        let mut max = [f32::NEG_INFINITY; D];
        let mut n = 0usize;
        for r in rows {
            for i in 0..D {
                if !r[i].is_finite() {
                    return None;
                }
                min[i] = min[i].min(r[i]);
                max[i] = max[i].max(r[i]);
            }
            n += 1;
        }
        if n == 0 { None } else { Self::new(min, max) }
    }

    /// Every dimension whose range is below `floor` widened to `floor`, centred where it was;
    /// wider dimensions unchanged. What a fit on data should use ([`FIT_MIN_RANGE`]): see there.
    #[must_use]
    pub fn widened(mut self, floor: f32) -> Self {
        for i in 0..D {
            let range = self.max[i] - self.min[i];
            if range < floor {
                let centre = 0.5 * (self.min[i] + self.max[i]);
                self.min[i] = centre - 0.5 * floor;
                self.max[i] = centre + 0.5 * floor;
            }
        }
        self
    }

    fn scale(&self, i: usize) -> Option<f32> {
        let range = self.max[i] - self.min[i];
        (range >= MIN_RANGE).then_some(range)
    }

    /// Maps data to normalised space.
    pub fn normalize(&self, x: &[f32; D]) -> [f32; D] {
        let mut out = [0.0; D];
        for i in 0..D {
            out[i] = match self.scale(i) {
                Some(r) => 2.0 * (x[i] - self.min[i]) / r - 1.0,
                None => x[i] - self.min[i],
            };
        }
        out
    }

    /// Maps normalised values back to data space.
    pub fn denormalize(&self, y: &[f32; D]) -> [f32; D] {
        let mut out = [0.0; D];
        for i in 0..D {
            out[i] = match self.scale(i) {
                Some(r) => (y[i] + 1.0) * 0.5 * r + self.min[i],
                None => y[i] + self.min[i],
            };
        }
        out
    }
}
