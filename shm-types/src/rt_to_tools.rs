//! Payloads from rt-loop to tools: `telemetry`.

use crate::header::{Header, zero_copy_payload};

/// Cycle statistics and correction activity, published by rt-loop a few times a second.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Payload header.
    pub header: Header,
    /// Control cycles run since start.
    pub cycles: u64,
    /// Cycles whose work finished after their deadline.
    pub deadline_misses: u64,
    /// Commands clamped by the safety envelope since start.
    pub envelope_clamps: u64,
    /// Record steps dropped because the recorder queue was full.
    pub recorder_drops: u64,
    /// Nudge packets dropped (malformed or out of order).
    pub nudge_drops: u64,
    /// Chunks received since start.
    pub chunks_received: u64,
    /// Sequence of the chunk being executed.
    pub chunk_seq: u64,
    /// Id of the adapter of the chunk being executed, 0 when none.
    pub adapter_id: u64,
    /// Wake-up latency of the last window: p99, ns.
    pub wake_latency_p99_ns: u32,
    /// Wake-up latency of the last window: max, ns.
    pub wake_latency_max_ns: u32,
    /// Cycle compute time of the last window: p99, ns.
    pub compute_p99_ns: u32,
    /// Cycle compute time of the last window: max, ns.
    pub compute_max_ns: u32,
    /// Norm of the current translation offset, m.
    pub offset_translation_m: f32,
    /// Angle of the current rotation offset, rad.
    pub offset_rotation_rad: f32,
    /// 1 while the nudge button is held.
    pub nudge_active: u32,
    /// 1 when the gate chose the adapted head for the current chunk.
    pub gate_open: u32,
    /// Loop state (see rt-loop's `LoopState`).
    pub state: u32,
    /// Wake-up latency p99 over every cycle since rt-loop started (5 µs resolution), ns: the
    /// figure to hold against `cyclictest` run beside it.
    pub wake_latency_run_p99_ns: u32,
}
zero_copy_payload!(Telemetry, "flowcorrect::Telemetry::v3");

const _: () = assert!(core::mem::size_of::<Telemetry>() == 24 + 64 + 40);
