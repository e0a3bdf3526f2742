//! The simulated clock: the world of the UR10 controller physics, the tabletop scene and the
//! depth camera stepped together ([`sim_world`]), and the evaluation that runs the stack's real
//! cores in it ([`evaluation`]): rollouts, the 6 × 5 grid, FlowCorrect correction experiments;
//! and [`parity`], the same rollouts on the live stack beside them.

pub mod cli;
pub mod evaluation;
pub mod parity;
pub mod sim_world;
