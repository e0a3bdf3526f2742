//! The inference process's integration tests, one binary: the allocation-free chunk path, the
//! serving core's schedule and its run-time guard on adapted chunks.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod allocations;
mod common;
mod guard;
mod server;
