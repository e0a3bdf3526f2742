//! `cyclictest` (rt-tests) beside the stack: started at the loop's priority and period, its
//! histogram parsed into the same summary as the loop's own wake-up latency, so the two can be
//! held against each other under the same load (the only fair reference on a kernel that is
//! not PREEMPT_RT, or in a VM that stalls now and then).

use std::process::{Child, Command, Stdio};

use crate::latency_stats::{Percentiles, percentiles_of_sorted};

/// Summary of one latency series, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LatencySummary {
    /// Samples.
    pub samples: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// Samples over the deadline.
    pub misses: u64,
}

impl LatencySummary {
    /// From nanosecond samples (sorted in place); `deadline_ns` counts misses.
    pub fn from_ns(samples: &mut [u32], deadline_ns: u64) -> Self {
        samples.sort_unstable();
        let p: Percentiles = percentiles_of_sorted(samples);
        Self {
            samples: samples.len() as u64,
            p50_us: p.p50 as f64 / 1e3,
            p99_us: p.p99 as f64 / 1e3,
            p999_us: p.p999 as f64 / 1e3,
            max_us: p.max as f64 / 1e3,
            misses: samples.iter().filter(|&&v| v as u64 > deadline_ns).count() as u64,
        }
    }

    /// One table row.
    pub fn row(&self, name: &str) -> String {
        format!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} |",
            self.samples, self.p50_us, self.p99_us, self.p999_us, self.max_us, self.misses
        )
    }
}

/// Header of the table [`LatencySummary::row`] fills.
pub const TABLE_HEADER: &str = "| series | samples | p50 µs | p99 µs | p99.9 µs | max µs | over deadline |\n|---|---|---|---|---|---|---|";

/// Starts `cyclictest` with one thread at `priority` (SCHED_FIFO), `period_us` interval,
/// memory locked, for `duration_s`, printing a µs histogram up to `hist_us`.
pub fn spawn_cyclictest(
    priority: i32,
    cpu: Option<usize>,
    period_us: u64,
    duration_s: u64,
    hist_us: u64,
) -> std::io::Result<Child> {
    let mut c = Command::new("cyclictest");
    c.args(["-q", "-m", "-t", "1"])
        .arg(format!("-p{priority}"))
        .arg(format!("-i{period_us}"))
        .arg(format!("-D{duration_s}"))
        .arg(format!("-h{hist_us}"));
    if let Some(cpu) = cpu {
        c.arg(format!("-a{cpu}"));
    }
    c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn()
}

/// Parses cyclictest's histogram output (`-h`): bucket lines `USEC COUNT`, plus
/// `# Histogram Overflows:` and `# Max Latencies:`. Samples past the histogram count as over
/// the deadline when the histogram ends at it.
pub fn parse_cyclictest(text: &str, deadline_us: u64) -> Result<LatencySummary, String> {
    let mut buckets: Vec<(u64, u64)> = Vec::new();
    let mut overflows = 0u64;
    let mut max_us = None;
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok());
        } else if !line.starts_with('#') {
            let mut it = line.split_whitespace();
            if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next())
                && let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>())
            {
                buckets.push((us, n));
            }
        }
    }
    let total: u64 = buckets.iter().map(|b| b.1).sum::<u64>() + overflows;
    if total == 0 {
        return Err("cyclictest printed no histogram".into());
    }
    let max = max_us.ok_or("cyclictest printed no max latency")?;
    let quantile = |q: f64| {
        let rank = (q * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for &(us, n) in &buckets {
            seen += n;
            if seen >= rank {
                return us as f64;
            }
        }
        max as f64
    };
    let misses = buckets
        .iter()
        .filter(|b| b.0 > deadline_us)
        .map(|b| b.1)
        .sum::<u64>()
        + overflows;
    Ok(LatencySummary {
        samples: total,
        p50_us: quantile(0.5),
        p99_us: quantile(0.99),
        p999_us: quantile(0.999),
        max_us: max as f64,
        misses,
    })
}
