//! rt-loop's integration tests, one binary: the core against scripted robots and inference, the nudge codec and filter (also over the whole f64 range, with the envelope), the config file, the set-up order and the zero-allocation loop.

// Test scenarios read top to bottom: long test functions are allowed.
#![allow(clippy::too_many_lines)]

mod common;
mod config_file;
mod control_core;
mod full_range;
mod nudge_filter;
mod nudge_packet;
mod pacing;
mod setup_order;
mod trajectory;
mod zero_alloc;
