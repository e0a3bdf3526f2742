//! Payloads from inference to tools: `inference_status`.

use crate::header::{Header, zero_copy_payload};

/// What the inference process is doing ([`InferenceStatus::state`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServingState {
    /// Every port is open and requests are answered: the process is ready.
    Serving = 1,
    /// The process is stopping; this is its last status.
    Stopped = 2,
}

impl ServingState {
    /// The state of a raw `state` field; `None` for a value this build does not know.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Serving),
            2 => Some(Self::Stopped),
            _ => None,
        }
    }
}

/// Serving statistics, published by inference once its ports are open (that first sample is
/// its readiness), then about once a second and when it stops.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InferenceStatus {
    /// Payload header (`seq` counts status samples).
    pub header: Header,
    /// Chunks served since start.
    pub chunks: u64,
    /// Chunk requests that got no chunk.
    pub failed: u64,
    /// Id of the adapter being served, 0 when none.
    pub adapter_id: u64,
    /// Inputs dropped (another layout version, a rejected adapter command).
    pub inputs_dropped: u64,
    /// Chunk records the recorder dropped (its queue was full).
    pub records_dropped: u64,
    /// Fraction of served chunks that ran the adapted head.
    pub gate_open_rate: f64,
    /// Chunk latency over the recent window: p50, µs.
    pub p50_us: u32,
    /// Chunk latency over the recent window: p99, µs.
    pub p99_us: u32,
    /// Chunk latency over the recent window: max, µs.
    pub max_us: u32,
    /// Version of the adapter being served, 0 when none.
    pub adapter_version: u32,
    /// [`ServingState`] as its `u32`.
    pub state: u32,
    /// Reserved, zero.
    pub reserved: u32,
}
zero_copy_payload!(InferenceStatus, "flowcorrect::InferenceStatus::v3");

const _: () = assert!(core::mem::size_of::<InferenceStatus>() == 24 + 48 + 24);

impl InferenceStatus {
    /// The adapter's version, when one is served.
    pub fn adapter(&self) -> Option<u32> {
        (self.adapter_id != 0).then_some(self.adapter_version)
    }

    /// The serving state, when this build knows it.
    pub fn serving_state(&self) -> Option<ServingState> {
        ServingState::from_u32(self.state)
    }
}
