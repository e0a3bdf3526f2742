//! Benchmark support shared by the `bench-*` binaries: the jitter benchmark's CPU load,
//! `cyclictest` run alongside, the percentile summary, and an in-process robot model
//! ([`jitter`]). Nothing in the product links this crate.

pub mod jitter;
