//! The benchmark support's integration tests, one binary.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod jitter_summary;
