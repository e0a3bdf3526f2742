//! Serving statistics: chunks served and failed, latency percentiles over the most recent
//! chunks, gate open rate. Fixed-size; the status line is formatted off the chunk path.

/// Latencies kept for the percentiles.
pub const LATENCY_WINDOW: usize = 1024;

/// Counters and a latency window.
pub struct Stats {
    served: u64,
    failed: u64,
    gate_open: u64,
    latencies_us: Vec<u32>,
    scratch: Vec<u32>,
}

impl Default for Stats {
    fn default() -> Self {
        Self::new()
    }
}

/// A summary of [`Stats`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Chunks served.
    pub served: u64,
    /// Requests that got no chunk.
    pub failed: u64,
    /// Median latency over the window, µs.
    pub p50_us: u32,
    /// 99th percentile latency over the window, µs.
    pub p99_us: u32,
    /// Largest latency over the window, µs.
    pub max_us: u32,
    /// Fraction of served chunks that used the adapter's head.
    pub gate_open_rate: f64,
}

/// The `q`-quantile (0..=1) of sorted values, nearest rank (0 when empty).
pub fn quantile(sorted: &[u32], q: f64) -> u32 {
    shm_types::stats::nearest_rank(sorted, q).unwrap_or(0)
}

impl Stats {
    /// Empty statistics, memory allocated here.
    pub fn new() -> Self {
        Self {
            served: 0,
            failed: 0,
            gate_open: 0,
            latencies_us: vec![0; LATENCY_WINDOW],
            scratch: Vec::with_capacity(LATENCY_WINDOW),
        }
    }

    /// Counts a served chunk.
    pub fn served(&mut self, latency_us: u32, gate_open: bool) {
        self.latencies_us[(self.served % LATENCY_WINDOW as u64) as usize] = latency_us;
        self.served += 1;
        self.gate_open += gate_open as u64;
    }

    /// Counts a request that got no chunk.
    pub fn failed(&mut self) {
        self.failed += 1;
    }

    /// The summary (sorts a copy of the window into preallocated scratch).
    pub fn summary(&mut self) -> Summary {
        let n = (self.served as usize).min(LATENCY_WINDOW);
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.latencies_us[..n]);
        self.scratch.sort_unstable();
        Summary {
            served: self.served,
            failed: self.failed,
            p50_us: quantile(&self.scratch, 0.5),
            p99_us: quantile(&self.scratch, 0.99),
            max_us: self.scratch.last().copied().unwrap_or(0),
            gate_open_rate: if self.served == 0 {
                0.0
            } else {
                self.gate_open as f64 / self.served as f64
            },
        }
    }
}
