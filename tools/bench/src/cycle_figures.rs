//! One loop run's per-cycle timings ([`rt_loop::control_loop::CycleTiming`]): collected into
//! preallocated series while the loop runs ([`Series`]), summarised afterwards
//! ([`CycleFigures`]), printed part by part as table rows.

use crate::jitter::LatencySummary;
use rt_loop::control_loop::CycleTiming;
use shm_types::dims::CONTROL_PERIOD_NS;

/// The summaries of a run's cycles.
#[derive(Clone, Debug)]
pub struct CycleFigures {
    /// Wake-up latency: from the deadline (timer pacing) or the state package's kernel
    /// receive stamp (robot pacing) to the loop running.
    pub wake: LatencySummary,
    /// The whole cycle, core and IO.
    pub cycle: LatencySummary,
    /// The core's `step` alone.
    pub core_step: LatencySummary,
    /// The core's `step` in the cycles that took a new chunk (about one in a hundred).
    pub core_step_chunk: LatencySummary,
    /// The core's `step` in the other cycles.
    pub core_step_no_chunk: LatencySummary,
    /// The cycle's IO part by part.
    pub io: IoFigures,
    /// Share of the cycles whose nudge socket and chunk port were read in the polling window
    /// before the state came (their IO parts then near zero), 0 … 1.
    pub inputs_early: f64,
}

impl CycleFigures {
    /// Table rows ([`crate::jitter::TABLE_HEADER`]'s) of the cycle part by part after its
    /// whole: the core's step split by whether a chunk came, then each part of the IO; every
    /// name after `prefix`.
    pub fn part_rows(&self, prefix: &str) -> Vec<String> {
        let mut rows = vec![
            self.core_step_chunk
                .row(&format!("{prefix}core step, cycles that took a chunk")),
            self.core_step_no_chunk
                .row(&format!("{prefix}core step, the other cycles")),
        ];
        for (name, part) in self.io.parts() {
            rows.push(part.row(&format!("{prefix}IO: {name}")));
        }
        rows
    }
}

/// A run's figures for each part of a cycle's IO ([`rt_loop::control_loop::IoSplit`]).
#[derive(Clone, Debug)]
pub struct IoFigures {
    /// Reading the robot's state (RTDE recv and decode).
    pub state: LatencySummary,
    /// Polling the nudge socket (UDP).
    pub nudge: LatencySummary,
    /// Taking a chunk from its port (iceoryx2).
    pub chunk: LatencySummary,
    /// Sending the command (RTDE encode and send).
    pub send: LatencySummary,
    /// Records, state, request and telemetry out (iceoryx2).
    pub publish: LatencySummary,
}

impl IoFigures {
    /// The parts in cycle order, each with the name the tables give it.
    pub fn parts(&self) -> [(&'static str, &LatencySummary); 5] {
        [
            ("robot state in (RTDE recv, decode)", &self.state),
            ("nudge socket poll (UDP)", &self.nudge),
            ("chunk port (iceoryx2)", &self.chunk),
            ("command out (RTDE encode, send)", &self.send),
            (
                "records, state, request, telemetry out (iceoryx2)",
                &self.publish,
            ),
        ]
    }
}

/// Every cycle's timings, ns, preallocated for the run: a full series drops the cycles after
/// it, so the observer allocates nothing while the loop runs.
pub(crate) struct Series {
    wake: Vec<u32>,
    cycle: Vec<u32>,
    core_step: Vec<u32>,
    core_step_chunk: Vec<u32>,
    core_step_no_chunk: Vec<u32>,
    /// State in, nudge, chunk port, send, publishing.
    io: [Vec<u32>; 5],
    /// Cycles whose inputs were read in the polling window.
    inputs_early: usize,
}

impl Series {
    /// Room for `cycles` cycles.
    pub(crate) fn with_capacity(cycles: usize) -> Self {
        let v = || Vec::with_capacity(cycles);
        Self {
            wake: v(),
            cycle: v(),
            core_step: v(),
            core_step_chunk: v(),
            core_step_no_chunk: v(),
            io: std::array::from_fn(|_| v()),
            inputs_early: 0,
        }
    }

    /// Cycles recorded.
    pub(crate) fn len(&self) -> usize {
        self.wake.len()
    }

    /// Adds one cycle, unless the series are full.
    pub(crate) fn push(&mut self, t: &CycleTiming) {
        if self.wake.len() == self.wake.capacity() {
            return;
        }
        let clip = |ns: u64| ns.min(u64::from(u32::MAX)) as u32;
        self.wake.push(clip(t.wake_latency_ns));
        self.cycle.push(clip(t.compute_ns));
        self.core_step.push(clip(t.core_step_ns));
        let by_chunk = if t.chunk {
            &mut self.core_step_chunk
        } else {
            &mut self.core_step_no_chunk
        };
        by_chunk.push(clip(t.core_step_ns));
        self.inputs_early += usize::from(t.inputs_early);
        let io = &t.io;
        let parts = [
            io.state_ns,
            io.nudge_ns,
            io.chunk_ns,
            io.send_ns,
            io.publish_ns,
        ];
        for (v, ns) in self.io.iter_mut().zip(parts) {
            v.push(clip(ns));
        }
    }

    /// The summaries, against the control period as the deadline.
    pub(crate) fn summaries(self) -> CycleFigures {
        let inputs_early = self.inputs_early as f64 / self.wake.len().max(1) as f64;
        let summary = |mut v: Vec<u32>| LatencySummary::from_ns(&mut v, CONTROL_PERIOD_NS);
        let [state, nudge, chunk, send, publish] = self.io.map(summary);
        CycleFigures {
            wake: summary(self.wake),
            cycle: summary(self.cycle),
            core_step: summary(self.core_step),
            core_step_chunk: summary(self.core_step_chunk),
            core_step_no_chunk: summary(self.core_step_no_chunk),
            io: IoFigures {
                state,
                nudge,
                chunk,
                send,
                publish,
            },
            inputs_early,
        }
    }
}
