//! The benchmark support's integration tests, one binary.

mod jitter_summary;
