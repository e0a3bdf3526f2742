//! The inference process's integration tests, one binary: the allocation-free chunk path and
//! the serving core's schedule.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod allocations;
mod server;
