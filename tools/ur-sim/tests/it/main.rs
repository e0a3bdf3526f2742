//! The UR10 simulator's integration tests, one binary: the RTDE session, the arm's physics and a client over TCP.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod client;
mod physics;
mod rtde_session;
