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

/// Width of a [`RunHistogram`] bucket, ns.
pub const HISTOGRAM_BUCKET_NS: u64 = 5_000;
/// Buckets of a [`RunHistogram`]: 5 µs wide up to 20 ms; later samples go to the last one.
pub const HISTOGRAM_BUCKETS: usize = 4_000;

/// A histogram of every sample since start (5 µs buckets to 20 ms, the rest in the last
/// bucket): whole-run percentiles as `cyclictest -h` reports them, in fixed memory, one
/// increment a sample.
#[derive(Clone, Debug)]
pub struct RunHistogram {
    counts: Box<[u32; HISTOGRAM_BUCKETS]>,
    total: u64,
}

impl Default for RunHistogram {
    fn default() -> Self {
        Self {
            counts: Box::new([0; HISTOGRAM_BUCKETS]),
            total: 0,
        }
    }
}

impl RunHistogram {
    /// An empty histogram (allocated here, before any loop runs).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a sample, ns.
    pub fn push(&mut self, ns: u64) {
        let i = ((ns / HISTOGRAM_BUCKET_NS) as usize).min(HISTOGRAM_BUCKETS - 1);
        self.counts[i] = self.counts[i].saturating_add(1);
        self.total += 1;
    }

    /// Adds every sample of `other`.
    pub fn merge(&mut self, other: &Self) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a = a.saturating_add(*b);
        }
        self.total += other.total;
    }

    /// Samples pushed.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// Nearest-rank quantile `q` (0 … 1) as the upper edge of its bucket, ns; 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.counts.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return (i as u64 + 1) * HISTOGRAM_BUCKET_NS;
            }
        }
        HISTOGRAM_BUCKETS as u64 * HISTOGRAM_BUCKET_NS
    }
}
