//! shm-types' integration tests, one binary: the shared-memory layouts, the episode files and pose properties.

mod episode_files;
mod layout;
mod pose_properties;
