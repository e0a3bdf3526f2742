//! The vocabulary every FlowCorrect-rs process shares.
//!
//! - [`dims`]: the fixed dimensions (observation history, horizons, action size, capacities).
//! - [`header`]: the header that starts every shared-memory payload.
//! - One module per direction of the iceoryx2 services ([`rt_to_inference`],
//!   [`inference_to_rt`], [`camera_to_inference`], [`trainer_to_inference`], [`rt_to_tools`], [`inference_to_tools`]),
//!   each holding `#[repr(C)]`, fixed-size payloads ready for zero-copy send.
//! - [`pose`], [`action`], [`offset`], [`interpolation`], [`normalization`]: stack-only SE(3)
//!   vocabulary on nalgebra (rotation vectors at the RTDE edge, 6D rotations in policy space,
//!   the correction offset with `⊕`/`⊖`).
//! - [`trainer_progress`]: the trainer's progress file (JSON), read by whoever waits on it.
//! - [`secret_file`]: reading keys that only their owner may read.
//! - [`stats`]: the nearest-rank quantile every report uses.
//! - [`clock`]: the clock the sans-IO cores take, real or simulated.
//! - `bus` (feature `bus`): the iceoryx2 service registry (name + payload type + the helper
//!   that opens it) and the adapter announcer.
#![deny(unsafe_op_in_unsafe_fn)]

pub mod action;
pub mod alloc_count;
#[cfg(feature = "bus")]
pub mod bus;
pub mod camera_to_inference;
pub mod clock;
pub mod dims;
pub mod episode;
pub mod header;
pub mod inference_to_rt;
pub mod inference_to_tools;
pub mod interpolation;
pub mod normalization;
pub mod offset;
pub mod pose;
pub mod rt_to_inference;
pub mod rt_to_tools;
pub mod secret_file;
pub mod services;
pub mod stats;
pub mod trainer_progress;
pub mod trainer_to_inference;

pub use action::Action;
pub use clock::{Clock, MonotonicClock, SimClock};
pub use header::Header;
pub use offset::Offset;
pub use pose::Pose;
