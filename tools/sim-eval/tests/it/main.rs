//! The simulated clock's integration tests, one binary: the scene's tasks, determinism, teacher and allocation; the world's arm; rollouts, grids, the correction rate and the trainer's replay check.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod correction_rate;
mod evaluation_grid;
mod evaluation_policy;
mod evaluation_rollout;
mod replay_check;
mod scene_alloc;
mod scene_demos;
mod scene_determinism;
mod scene_tasks;
mod scene_teacher;
mod sim_world_arm;
