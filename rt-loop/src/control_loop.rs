//! The process loop around the core: one cycle reads the robot, the nudge socket and the chunk
//! port, runs the core, sends the command, publishes state, request and telemetry, and pushes
//! records; [`ControlLoop::run`] paces cycles with absolute-deadline sleeps. Everything is
//! allocated in [`ControlLoop::new`]; a cycle allocates nothing.

use std::sync::atomic::{AtomicBool, Ordering};

use shm_types::clock::monotonic_now_ns;
use shm_types::dims::CONTROL_PERIOD_NS;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::rt_to_inference::{
    FLAG_COMMANDING, FLAG_CORRECTING, FLAG_SCRIPT_RUNNING, FLAG_STOPPED, RobotState,
};
use shm_types::rt_to_tools::Telemetry;

use crate::control_core::{
    Command, ControlCore, CoreConfig, CycleInput, CycleOutput, LoopState, StopReason,
};
use crate::latency_stats::{LatencyWindow, RunHistogram};
use crate::nudge_input::NudgeInput;
use crate::nudge_packet::NudgeIntake;
use crate::ports::LoopPorts;
use crate::recorder::{RecordItem, RecordSink};
use crate::robot_link::{LinkError, RobotLink, feedback_of};

/// Cycles between two telemetry samples (5 Hz).
pub const TELEMETRY_EVERY: u64 = 25;
/// Samples in each statistics window (1 s at 125 Hz, rounded up).
pub const STATS_WINDOW: usize = 128;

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
}

/// The loop and everything it owns.
pub struct ControlLoop<'q, L: RobotLink> {
    core: ControlCore,
    link: L,
    ports: Option<LoopPorts>,
    nudge: Option<NudgeInput>,
    intake: NudgeIntake,
    sink: Option<RecordSink<'q>>,
    state: RobotState,
    chunk: ActionChunk,
    state_seq: u64,
    telemetry_seq: u64,
    last_chunk_seq: u64,
    last_adapter: u64,
    last_gate_open: u32,
    /// Wake-up latency of the last cycles, ns.
    pub wake_latency: LatencyWindow<STATS_WINDOW>,
    /// Compute time of the last cycles, ns.
    pub compute: LatencyWindow<STATS_WINDOW>,
    /// Wake-up latency of every cycle since start (whole-run percentiles, as cyclictest's).
    pub wake_histogram: RunHistogram,
    /// Counters.
    pub counters: LoopCounters,
    /// Fault drill: panic in the loop body once this many cycles ran.
    panic_after_cycles: Option<u64>,
}

impl<'q, L: RobotLink> ControlLoop<'q, L> {
    /// Waits (up to `timeout_ns`) for the first robot state, then builds the core from it.
    pub fn new(
        config: CoreConfig,
        mut link: L,
        ports: Option<LoopPorts>,
        nudge: Option<NudgeInput>,
        sink: Option<RecordSink<'q>>,
        episode: u64,
        timeout_ns: u64,
    ) -> Result<Self, LinkError> {
        let mut state = RobotState::default();
        let give_up = monotonic_now_ns() + timeout_ns;
        while !link.poll_state(&mut state)? {
            if monotonic_now_ns() > give_up {
                return Err(LinkError::Closed);
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let now = monotonic_now_ns().max(state.header.stamp_ns);
        let core = ControlCore::new(config, &feedback_of(&state), now, episode);
        let intake = nudge
            .as_ref()
            .and_then(|n| n.key().cloned())
            .map_or_else(NudgeIntake::new, NudgeIntake::with_key);
        Ok(Self {
            core,
            link,
            ports,
            nudge,
            intake,
            sink,
            state,
            chunk: ActionChunk::default(),
            state_seq: 0,
            telemetry_seq: 0,
            last_chunk_seq: 0,
            last_adapter: 0,
            last_gate_open: 0,
            wake_latency: LatencyWindow::new(),
            compute: LatencyWindow::new(),
            wake_histogram: RunHistogram::new(),
            counters: LoopCounters::default(),
            panic_after_cycles: None,
        })
    }

    /// Fault drill: the loop body panics once `cycles` cycles ran (`rt-loop
    /// --drill-panic-after-cycles`), to show what a bug in the loop does to the arm: the
    /// unwinding stops the servo program and finishes the recording.
    pub fn set_panic_after_cycles(&mut self, cycles: Option<u64>) {
        self.panic_after_cycles = cycles;
    }

    /// The core.
    pub fn core(&self) -> &ControlCore {
        &self.core
    }

    /// The robot link.
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The robot link, mutably (to end the session after the loop stopped).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// Nudge datagrams dropped because another address than the device sent them.
    pub fn nudge_foreign(&self) -> u64 {
        self.nudge.as_ref().map_or(0, |n| n.foreign)
    }

    /// The nudge intake (packet order, drops).
    pub fn intake(&self) -> &NudgeIntake {
        &self.intake
    }

    /// Record items dropped because the recorder queue was full.
    pub fn recorder_drops(&self) -> u64 {
        self.sink.as_ref().map_or(0, |s| s.dropped)
    }

    /// Asks for a safe stop at the next cycle.
    pub fn request_stop(&mut self) {
        self.core.request_stop();
    }

    /// One cycle at `now_ns`.
    pub fn cycle(&mut self, now_ns: u64) -> CycleOutput {
        self.counters.cycles += 1;
        match self.link.poll_state(&mut self.state) {
            Ok(_) => {}
            Err(_) => self.counters.link_errors += 1,
        }
        if let Some(n) = self.nudge.as_mut() {
            n.poll(&mut self.intake, now_ns);
        }
        let got_chunk = self
            .ports
            .as_mut()
            .is_some_and(|p| p.receive_chunk(&mut self.chunk));
        if got_chunk {
            self.counters.chunks_received += 1;
        }
        let feedback = feedback_of(&self.state);
        let out = self.core.step(&CycleInput {
            now_ns,
            robot: &feedback,
            nudge: self.intake.latest(),
            chunk: got_chunk.then_some(&self.chunk),
        });
        if !matches!(out.command, Command::Idle) && self.link.send(&out.command).is_err() {
            self.counters.link_errors += 1;
        }
        if out.chunk_accepted {
            self.last_chunk_seq = self.chunk.request_seq;
            self.last_adapter = self.chunk.adapter_id;
            self.last_gate_open = self.chunk.gate_open;
            if let Some(s) = self.sink.as_mut() {
                s.push(RecordItem::Chunk(self.chunk));
            }
        }
        if let (Some(step), Some(s)) = (out.step, self.sink.as_mut()) {
            s.push(RecordItem::Step(step));
        }
        if let Some(ports) = self.ports.as_mut() {
            if let Some(request) = &out.request {
                ports.publish_chunk_request(request);
            }
            self.state_seq += 1;
            let mut published = self.state;
            published.header = Header::new(self.state_seq, self.state.header.stamp_ns);
            published.flags = self.state.flags & FLAG_SCRIPT_RUNNING;
            if matches!(out.command, Command::Servo { .. }) {
                published.flags |= FLAG_COMMANDING;
            }
            if self.core.filter().mask() {
                published.flags |= FLAG_CORRECTING;
            }
            if matches!(out.stop_reason, Some(StopReason::RobotNotNormal { .. })) {
                published.flags |= FLAG_STOPPED;
            }
            ports.publish_robot_state(&published);
            if self.counters.cycles.is_multiple_of(TELEMETRY_EVERY) {
                let t = self.telemetry(now_ns, &out);
                if let Some(ports) = self.ports.as_mut() {
                    ports.publish_telemetry(&t);
                }
            }
        }
        out
    }

    /// The telemetry sample for now.
    pub fn telemetry(&mut self, now_ns: u64, out: &CycleOutput) -> Telemetry {
        self.telemetry_seq += 1;
        let wake = self.wake_latency.percentiles();
        let compute = self.compute.percentiles();
        Telemetry {
            header: Header::new(self.telemetry_seq, now_ns),
            cycles: self.counters.cycles,
            deadline_misses: self.counters.deadline_misses,
            envelope_clamps: self.core.envelope().clamps,
            recorder_drops: self.recorder_drops(),
            nudge_drops: self.intake.dropped() + self.nudge_foreign(),
            chunks_received: self.counters.chunks_received,
            chunk_seq: self.last_chunk_seq,
            adapter_id: self.last_adapter,
            wake_latency_p99_ns: wake.p99,
            wake_latency_max_ns: wake.max,
            compute_p99_ns: compute.p99,
            compute_max_ns: compute.max,
            offset_translation_m: out.offset.translation.norm() as f32,
            offset_rotation_rad: out.offset.angle() as f32,
            nudge_active: out.nudge_active as u32,
            gate_open: self.last_gate_open,
            state: out.state as u32,
            wake_latency_run_p99_ns: self.wake_histogram.quantile_ns(0.99).min(u32::MAX as u64)
                as u32,
        }
    }

    /// Runs cycles at 125 Hz on CLOCK_MONOTONIC until the core stops (or `stop` is raised,
    /// which stops the robot safely first); returns why it stopped.
    pub fn run(&mut self, stop: &AtomicBool) -> StopReason {
        self.run_observed(stop, |_, _| {})
    }

    /// [`Self::run`], calling `observe(wake_latency_ns, compute_ns)` after every cycle (for
    /// benchmarks; it must not allocate on a real-time run).
    pub fn run_observed(
        &mut self,
        stop: &AtomicBool,
        mut observe: impl FnMut(u64, u64),
    ) -> StopReason {
        let mut deadline = monotonic_now_ns() + CONTROL_PERIOD_NS;
        loop {
            crate::rt_setup::sleep_until(deadline);
            let wake = monotonic_now_ns();
            if stop.load(Ordering::Relaxed) {
                self.core.request_stop();
            }
            let out = self.cycle(wake);
            if self.panic_after_cycles == Some(self.counters.cycles) {
                panic!(
                    "fault drill: panic in the loop body after {} cycles",
                    self.counters.cycles
                );
            }
            let done = monotonic_now_ns();
            self.wake_latency.push(wake.saturating_sub(deadline));
            self.wake_histogram.push(wake.saturating_sub(deadline));
            self.compute.push(done - wake);
            observe(wake.saturating_sub(deadline), done - wake);
            if done > deadline + CONTROL_PERIOD_NS {
                self.counters.deadline_misses += 1;
            }
            if out.state == LoopState::Stopped {
                return out.stop_reason.unwrap_or(StopReason::Requested);
            }
            deadline += CONTROL_PERIOD_NS;
            if deadline + CONTROL_PERIOD_NS < done {
                // Overran by more than a period: skip the missed slots instead of bursting.
                deadline = done - (done - deadline) % CONTROL_PERIOD_NS + CONTROL_PERIOD_NS;
            }
        }
    }
}
