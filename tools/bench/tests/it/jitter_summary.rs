//! The benchmark's summaries: cyclictest's histogram output and our own samples.

use bench::jitter::{LatencySummary, parse_cyclictest};

const CYCLICTEST: &str = "# /dev/cpu_dma_latency set to 0us
000000 000000
000001 000000
000037 000050
000085 000045
000098 000004
# Total: 000000099
# Min Latencies: 00037
# Avg Latencies: 00358
# Max Latencies: 07564
# Histogram Overflows: 00001
# Histogram Overflow at cycle number:
# Thread 0: 00017
";

#[test]
fn cyclictest_histogram_is_read() {
    let s = parse_cyclictest(CYCLICTEST, 90).unwrap();
    assert_eq!(s.samples, 100);
    assert_eq!(s.p50_us, 37.0);
    assert_eq!(s.p99_us, 98.0);
    assert_eq!(
        s.p999_us, 7564.0,
        "the overflow is past the histogram: the max stands in"
    );
    assert_eq!(s.max_us, 7564.0);
    assert_eq!(
        s.misses, 5,
        "4 samples at 98 µs and 1 overflow exceed 90 µs"
    );
    assert!(parse_cyclictest("# nothing\n", 8000).is_err());
}

#[test]
fn own_samples_summarise_by_nearest_rank() {
    let mut v: Vec<u32> = (1..=1000).map(|i| i * 1000).collect();
    let s = LatencySummary::from_ns(&mut v, 990_000);
    assert_eq!(
        (s.p50_us, s.p99_us, s.p999_us, s.max_us),
        (500.0, 990.0, 999.0, 1000.0)
    );
    assert_eq!(s.misses, 10);
}
