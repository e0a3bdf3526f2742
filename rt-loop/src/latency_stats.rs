//! Fixed-size latency windows: percentiles without allocation (the window is sorted in a copy
//! on the stack).

/// A ring of the last `N` samples, ns.
#[derive(Clone, Debug)]
pub struct LatencyWindow<const N: usize> {
    samples: [u32; N],
    len: usize,
    next: usize,
}

impl<const N: usize> Default for LatencyWindow<N> {
    fn default() -> Self {
        Self {
            samples: [0; N],
            len: 0,
            next: 0,
        }
    }
}

/// Percentiles of a window, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Percentiles {
    /// Median.
    pub p50: u32,
    /// 99th percentile.
    pub p99: u32,
    /// 99.9th percentile.
    pub p999: u32,
    /// Largest.
    pub max: u32,
}

/// Percentiles of `sorted` (ascending; empty gives zeros): nearest-rank.
pub fn percentiles_of_sorted(sorted: &[u32]) -> Percentiles {
    if sorted.is_empty() {
        return Percentiles::default();
    }
    let rank = |q: f64| shm_types::stats::nearest_rank(sorted, q).unwrap_or(0);
    Percentiles {
        p50: rank(0.50),
        p99: rank(0.99),
        p999: rank(0.999),
        max: sorted[sorted.len() - 1],
    }
}

impl<const N: usize> LatencyWindow<N> {
    /// An empty window.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a sample (saturating at u32::MAX ns).
    pub fn push(&mut self, ns: u64) {
        self.samples[self.next] = ns.min(u32::MAX as u64) as u32;
        self.next = (self.next + 1) % N;
        self.len = (self.len + 1).min(N);
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Percentiles of the samples held.
    pub fn percentiles(&self) -> Percentiles {
        let mut copy = self.samples;
        let held = &mut copy[..self.len];
        held.sort_unstable();
        percentiles_of_sorted(held)
    }
}
