//! The UR10 simulator's integration tests, one binary: the RTDE session, the arm's physics and a client over TCP.

mod client;
mod physics;
mod rtde_session;
