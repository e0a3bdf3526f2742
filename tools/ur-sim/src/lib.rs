//! The UR10 (CB3) controller simulator: what a client of a real controller sees, from RTDE to
//! the dashboard.
//!
//! - [`kinematics`]: UR10 DH forward and inverse kinematics.
//! - [`arm`]: the arm physics (servoj tracking, limits, protective stops, modes, gripper).
//! - [`registers`], [`program`], [`sim`]: registers, the emulated programs (`ur-rtde`'s
//!   control script and this project's servo program) and [`UrSim`], the whole controller as a
//!   sans-IO struct stepped by a passed-in clock.
//! - [`fields`], [`rtde_session`]: RTDE field table and the controller side of one connection.
//! - [`dashboard`], [`server`]: the socket edge (RTDE 30004, script 30002/30003, dashboard 29999);
//!   the dashboard also takes the simulator's fault commands (`sim protective stop`,
//!   `sim emergency stop`, `sim release emergency stop`).
//! - [`command_timing`]: per controller cycle, the age of the command it used and the cycles
//!   that saw no new command or skipped one (printed when a client disconnects).
//! - [`trace`]: the per-cycle record of what the arm did (`--trace`), read by fault tests.
//!
//! In-process use (scene, evaluation): build a [`UrSim`], write the input registers (or call
//! [`arm::Arm::servo_tcp`] / [`arm::Arm::set_gripper_target`] directly), call
//! [`UrSim::step`] with the simulated time, read [`arm::Arm::tcp_pose`] and
//! [`arm::Arm::gripper_opening`].

pub mod arm;
pub mod cli;
pub mod command_timing;
pub mod dashboard;
pub mod fields;
pub mod kinematics;
pub mod program;
pub mod registers;
pub mod rtde_session;
pub mod server;
pub mod sim;
pub mod trace;

pub use arm::{Arm, ArmConfig, Fault, ServoParams};
pub use server::{BoundAddrs, ServerConfig, UrSimServer};
pub use sim::{SimConfig, UrSim};
