//! Cross-process integration tests, one binary: inference over iceoryx2, rt-loop against the UR10 simulator, the reference RTDE client against the simulator, faults injected into the real processes.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod command_lines;
mod fault_tools;
mod faults;
mod inference_ipc;
mod inference_stack;
mod rt_loop_sim;
mod rt_loop_try_receive;
mod ur_rtde_client;
