//! shm-types' integration tests, one binary: the shared-memory layouts, the episode files and pose properties.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod episode_files;
mod layout;
mod pose_properties;
