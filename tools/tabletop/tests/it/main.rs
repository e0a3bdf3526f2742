//! The tabletop scene's integration tests, one binary.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod camera;
mod placements;
