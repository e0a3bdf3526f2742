//! The one quantile every report of the stack uses: nearest rank over sorted samples, so that
//! rt-loop's telemetry, inference's status, the demo's report and the benchmarks agree on what
//! "p99" means.

/// The `q`-quantile (`q` in 0..=1) of `sorted` (ascending) by nearest rank: the smallest sample
/// with at least `q` of the samples at or below it. `None` when there are no samples.
pub fn nearest_rank<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::nearest_rank;

    #[test]
    fn nearest_rank_picks_the_sample_at_or_above_the_fraction() {
        let v: Vec<u32> = (1..=100).collect();
        assert_eq!(nearest_rank(&v, 0.5), Some(50));
        assert_eq!(nearest_rank(&v, 0.99), Some(99));
        assert_eq!(nearest_rank(&v, 1.0), Some(100));
        assert_eq!(nearest_rank(&v, 0.0), Some(1));
        assert_eq!(nearest_rank(&[7.5f64], 0.99), Some(7.5));
        assert_eq!(nearest_rank::<u32>(&[], 0.5), None);
    }
}
