//! rt-check's integration tests, one binary: every check on fixture machines (a tuned
//! PREEMPT_RT box, a generic distribution kernel, files missing), the systemd units against
//! their committed copies, the command line's exit codes, and the real probe on this machine.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod checks;
mod cli;
mod fixtures;
mod this_machine;
mod units;
