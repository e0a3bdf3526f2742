//! Benchmark support shared by the `bench` command and the `bench-*` binaries: the jitter
//! benchmark's CPU load, `cyclictest` run alongside, the percentile summary and an
//! in-process robot model ([`jitter`]); one run of the 125 Hz loop ([`loop_run`]) with its
//! per-cycle timings ([`cycle_figures`]), its
//! ur_rtde-style peer ([`timer_peer`]) and the floor under its command's send
//! ([`bare_send`]). Chunk delivery over iceoryx2 against a Unix socket ([`delivery`]); chunk
//! inference against its FLOP bound ([`graphs`]); FlowCorrect against retraining ([`fc_rt`]). Nothing
//! in the product links this crate.

pub mod bare_send;
pub mod cycle_figures;
pub mod delivery;
pub mod fc_rt;
pub mod graphs;
pub mod jitter;
pub mod loop_run;
pub mod timer_peer;
