//! The 125 Hz control loop: sans-IO core (chunk scheduling and interpolation, nudge filter, safety envelope, watchdogs) and its edges (RTDE client, UDP nudge input, iceoryx2 ports, recorder, real-time set-up).
//!
//! - Core (no IO, clock passed in): [`control_core`] over [`chunk_schedule`], [`nudge_filter`],
//!   [`trajectory`] (the smooth command), [`envelope`], [`command_stats`]; the nudge packet codec [`nudge_packet`] and its optional shared-key
//!   authentication [`nudge_auth`].
//! - Edges: [`robot_link`] (the robot as the loop sees it), [`rtde_link`] (the loop's robot over RTDE), [`nudge_input`] (UDP), [`ports`]
//!   (iceoryx2), [`recorder`] (SPSC queue and episode writer thread), [`rt_setup`]
//!   (SCHED_FIFO, mlockall, affinity, stack), [`cyclictest`] (the reference latency beside
//!   it), [`control_loop`] (one cycle and the 125 Hz pacing),
//!   [`config`] (TOML file); the process around them: [`app`], [`run_summary`] (what it
//!   reports at exit).

pub mod app;
pub mod chunk_schedule;
pub mod command_stats;
pub mod config;
pub mod control_core;
pub mod control_loop;
pub mod cyclictest;
pub mod envelope;
pub mod latency_stats;
pub mod nudge_auth;
pub mod nudge_filter;
pub mod nudge_input;
pub mod nudge_packet;
pub mod ports;
pub mod recorder;
pub mod robot_link;
pub mod rt_setup;
pub mod rtde_link;
pub mod run_summary;
pub mod trajectory;
