//! What the process loop counts and times: its counters over a run, and each cycle's timing
//! part by part.

/// Counters of the process loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that finished after their deadline.
    pub deadline_misses: u64,
    /// Robot link errors.
    pub link_errors: u64,
    /// Chunks received from the port (accepted or not).
    pub chunks_received: u64,
    /// Robot-paced cycles that ran without a new state: none arrived within two periods.
    pub state_timeouts: u64,
    /// Cycles whose core was warmed before they were due (the others' state came before the
    /// warm-up's time, or the warm-up is off).
    pub warm_ups: u64,
}

/// What one cycle took.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleTiming {
    /// How late the cycle started (see [`super::ControlLoop::run_observed`]), ns.
    pub wake_latency_ns: u64,
    /// The whole cycle: robot link, nudge socket, chunk port, core, sending, publishing and
    /// records, ns.
    pub compute_ns: u64,
    /// The core's `step` alone, the pure computation within `compute_ns`, ns.
    pub core_step_ns: u64,
    /// Where the rest of `compute_ns` went.
    pub io: IoSplit,
    /// Whether a chunk came from its port this cycle (the core converted and took it).
    pub chunk: bool,
    /// Whether the nudge socket and the chunk port were read in the polling window, just
    /// before the state came, instead of in the cycle (their parts of `io` are then only the
    /// check that they were).
    pub inputs_early: bool,
}

/// The IO of one cycle, part by part (the parts and the core's step add up to the cycle's
/// `compute_ns` but for the few clock reads between them), ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IoSplit {
    /// Reading the robot's state from the link (RTDE: `recv` and decode).
    pub state_ns: u64,
    /// Polling the nudge socket (UDP `recvfrom`, authentication, the filter's intake).
    pub nudge_ns: u64,
    /// Taking a chunk from its port (iceoryx2).
    pub chunk_ns: u64,
    /// Sending the command to the link (RTDE: encode and `send`).
    pub send_ns: u64,
    /// Queueing the records, publishing state, request and telemetry (iceoryx2).
    pub publish_ns: u64,
}
