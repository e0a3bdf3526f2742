//! The rtde crate's integration tests, one binary: the codec (round trips, malformed input),
//! the client against scripted controllers, and the zero-allocation cycle.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod alloc;
mod client_errors;
mod codec;
