//! The tabletop scene's integration tests, one binary.

mod camera;
