//! The nudge senders' integration tests, one binary.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod senders;
