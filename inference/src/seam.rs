//! Which rows of a new chunk the chunk served before it guides, and how strongly
//! ([`policy::seam_guide`] does the guiding inside the flow integration).
//!
//! Time base (rt-loop's): row `k` of a chunk is due at `start + (k − first) · 0.1 s`. For each
//! row of the new chunk the previous chunk's row at the same time is found (interpolated
//! linearly in normalised space when the two time bases are not whole rows apart). A row due
//! before the new chunk's start lies in time the previous chunk drove the robot through, and is
//! pinned to it (weight 1); the `decay_rows` rows from the start on get weights falling
//! linearly from 1 towards 0, so the new chunk takes over gradually; later rows, and rows the
//! previous chunk does not reach, are free. A new episode forgets the previous chunk.

use policy::runner::ChunkMatrix;
use policy::seam_guide::SeamGuide;
use shm_types::dims::{ACTION_PERIOD_NS, H_PRED};

/// Seam guidance settings (`inference --seam-guide --seam-decay-rows N`). Off by default: on
/// the bundled pick-and-place policy it made the seams 4× smaller but did not raise success on
/// the grid (see `docs/notes.md`, 2026-12-21, fifth session).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeamConfig {
    /// Whether new chunks are guided by the chunk before them.
    pub enabled: bool,
    /// Rows from the new chunk's start over which the guide's weight falls to 0.
    pub decay_rows: u32,
}

impl Default for SeamConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            decay_rows: 2,
        }
    }
}

/// The command-line form of [`SeamConfig`], shared by `inference` and the evaluation tools so
/// that live and simulated-clock runs are guided alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::Args)]
pub struct SeamArgs {
    /// Pin each new chunk's first rows to the chunk served before it while it is sampled (the
    /// rows due before its start fully), so that consecutive chunks agree where they meet.
    #[arg(long)]
    pub seam_guide: bool,
    /// Rows from a new chunk's start over which its pinning to the chunk before it falls to 0
    /// (rows due before the start are pinned fully).
    #[arg(long, value_name = "ROWS", default_value_t = SeamConfig::default().decay_rows,
          value_parser = clap::value_parser!(u32).range(0..=H_PRED as i64))]
    pub seam_decay_rows: u32,
}

impl SeamArgs {
    /// The settings these flags give.
    pub fn config(&self) -> SeamConfig {
        SeamConfig {
            enabled: self.seam_guide,
            decay_rows: self.seam_decay_rows,
        }
    }
}

/// The chunk served last in an episode, in normalised policy space.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Served {
    episode: u64,
    start_ns: u64,
    first: u32,
    x: ChunkMatrix,
}

/// The memory of the chunk served last.
#[derive(Clone, Debug, Default)]
pub struct SeamMemory {
    last: Option<Served>,
}

impl SeamMemory {
    /// Remembers a chunk just served: its episode, start, first executed row and normalised
    /// rows.
    pub fn remember(&mut self, episode: u64, start_ns: u64, first: u32, x: &ChunkMatrix) {
        self.last = Some(Served {
            episode,
            start_ns,
            first,
            x: *x,
        });
    }

    /// Forgets the chunk served last (a reset).
    pub fn forget(&mut self) {
        self.last = None;
    }

    /// The guide for a chunk of `episode` starting at `start_ns` with first executed row
    /// `first` into `out`; [`SeamGuide::NONE`] when guidance is off, no chunk of the same
    /// episode was served, or none of its rows overlaps the new one.
    pub fn guide(
        &self,
        cfg: &SeamConfig,
        episode: u64,
        start_ns: u64,
        first: u32,
        out: &mut SeamGuide,
    ) {
        *out = SeamGuide::NONE;
        let Some(prev) = self.last.filter(|p| cfg.enabled && p.episode == episode) else {
            return;
        };
        let period = ACTION_PERIOD_NS as f64;
        let shift = (start_ns as f64 - prev.start_ns as f64) / period;
        for j in 0..H_PRED {
            // Rows of the new chunk after its start, and where row j falls in the previous one.
            let ahead = j as f64 - f64::from(first);
            let p = f64::from(prev.first) + shift + ahead;
            if !(0.0..=(H_PRED - 1) as f64).contains(&p) {
                continue;
            }
            let w = if ahead < 0.0 {
                1.0
            } else {
                1.0 - (ahead + 1.0) / (f64::from(cfg.decay_rows) + 1.0)
            };
            if w <= 0.0 {
                continue;
            }
            let (k, frac) = (p.floor() as usize, (p - p.floor()) as f32);
            let next = (k + 1).min(H_PRED - 1);
            for (i, v) in out.rows[j].iter_mut().enumerate() {
                *v = prev.x[k][i] * (1.0 - frac) + prev.x[next][i] * frac;
            }
            out.weights[j] = w as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::dims::{ACTION_DIM, H_EXEC};

    fn ramp() -> ChunkMatrix {
        let mut x = [[0.0; ACTION_DIM]; H_PRED];
        for (k, row) in x.iter_mut().enumerate() {
            row.fill(k as f32);
        }
        x
    }

    #[test]
    fn rows_before_the_start_are_pinned_to_the_previous_chunk_at_the_same_time() {
        let mut m = SeamMemory::default();
        let cfg = SeamConfig {
            enabled: true,
            decay_rows: 2,
        };
        let start = 1_000 * ACTION_PERIOD_NS;
        m.remember(7, start, 2, &ramp());
        let next = start + H_EXEC as u64 * ACTION_PERIOD_NS;
        let mut g = SeamGuide::NONE;
        m.guide(&cfg, 7, next, 3, &mut g);
        // New row j is due at next + (j − 3) periods = previous row 2 + 10 + j − 3 = j + 9.
        for j in 0..3 {
            assert_eq!(g.weights[j], 1.0, "row {j}");
            assert_eq!(g.rows[j][0], (j + 9) as f32);
        }
        // From the start on: 2/3, 1/3, then free; rows past the previous chunk's end are free.
        assert!((g.weights[3] - 2.0 / 3.0).abs() < 1e-6 && g.rows[3][0] == 12.0);
        assert!((g.weights[4] - 1.0 / 3.0).abs() < 1e-6 && g.rows[4][0] == 13.0);
        assert!(g.weights[5..].iter().all(|w| *w == 0.0));
        assert!(g.check().is_ok());
    }

    #[test]
    fn no_guide_across_episodes_when_off_or_without_overlap() {
        let mut m = SeamMemory::default();
        let mut g = SeamGuide::NONE;
        let cfg = SeamConfig {
            enabled: true,
            ..SeamConfig::default()
        };
        m.guide(&cfg, 1, 0, 1, &mut g);
        assert!(!g.is_active(), "nothing served yet");
        m.remember(1, ACTION_PERIOD_NS * 100, 1, &ramp());
        m.guide(&cfg, 2, ACTION_PERIOD_NS * 110, 1, &mut g);
        assert!(!g.is_active(), "another episode");
        m.guide(&SeamConfig::default(), 1, ACTION_PERIOD_NS * 110, 1, &mut g);
        assert!(!g.is_active(), "off");
        m.guide(&cfg, 1, ACTION_PERIOD_NS * 200, 1, &mut g);
        assert!(!g.is_active(), "no overlap");
        m.forget();
        m.guide(&cfg, 1, ACTION_PERIOD_NS * 110, 1, &mut g);
        assert!(!g.is_active(), "forgotten");
    }

    #[test]
    fn a_start_between_rows_interpolates_the_previous_chunk() {
        let mut m = SeamMemory::default();
        m.remember(1, 0, 1, &ramp());
        let mut g = SeamGuide::NONE;
        // Half a period after row 1 + 5: the new chunk's row 0 (first 1) is due at 4.5 rows
        // after the previous start, i.e. its row 5.5.
        let on = SeamConfig {
            enabled: true,
            decay_rows: 2,
        };
        m.guide(&on, 1, 55 * ACTION_PERIOD_NS / 10, 1, &mut g);
        assert_eq!(g.weights[0], 1.0);
        assert!((g.rows[0][0] - 5.5).abs() < 1e-6);
    }
}
