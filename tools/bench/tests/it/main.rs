//! The benchmark support's integration tests, one binary.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod fc_rt_data;
mod jitter_summary;
