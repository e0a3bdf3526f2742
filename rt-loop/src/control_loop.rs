//! The process loop around the core: one cycle reads the robot, the nudge socket and the chunk
//! port, runs the core, sends the command, publishes state, request and telemetry, and pushes
//! records; [`ControlLoop::run`] paces cycles on the loop's own absolute deadlines or on the
//! robot's state packages (`wait`). Everything is allocated in [`ControlLoop::new`]; a cycle
//! allocates nothing.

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
use crate::rt_setup::Pacing;

mod figures;
mod wait;

pub use figures::{CycleTiming, IoSplit, LoopCounters};

/// Cycles between two telemetry samples (5 Hz).
pub const TELEMETRY_EVERY: u64 = 25;
/// Samples in each statistics window (1 s at 125 Hz, rounded up).
pub const STATS_WINDOW: usize = 128;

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
    /// Time of the core's `step` alone (pure computation, no IO) in every cycle since
    /// start, ns.
    pub core_step_histogram: RunHistogram,
    /// Time of every whole cycle (wake-up to the end of its IO) since start, ns.
    pub compute_histogram: RunHistogram,
    /// The core's `step` in the last cycle, ns.
    last_core_step_ns: u64,
    /// The last cycle's IO, part by part.
    last_io: IoSplit,
    /// Whether the last cycle got a chunk.
    last_got_chunk: bool,
    /// The nudge socket and the chunk port were read in the polling window of the wait that
    /// ended in this cycle's state (taken, and cleared, by the cycle).
    inputs_early: bool,
    /// A chunk read from the port and not yet given to the core (in `chunk`).
    chunk_waiting: bool,
    /// Whether the last cycle's inputs were read early.
    last_inputs_early: bool,
    /// Whether the polling window reads the other inputs ([`Self::set_early_inputs`]).
    early_inputs: bool,
    /// Wake-up latency of every cycle since start (whole-run percentiles, as cyclictest's).
    pub wake_histogram: RunHistogram,
    /// Counters.
    pub counters: LoopCounters,
    /// Fault drill: panic in the loop body once this many cycles ran.
    panic_after_cycles: Option<u64>,
    /// What starts a cycle.
    pacing: Pacing,
    /// How long before a cycle is due the core is warmed (0: never), ns.
    warm_up_ns: u64,
    /// Robot pacing: how long before the state is due the loop polls for it (0: never), ns.
    spin_ns: u64,
    /// The copy of the core the warm-up steps (and discards).
    scratch: ControlCore,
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
        let scratch = core.clone();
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
            core_step_histogram: RunHistogram::new(),
            compute_histogram: RunHistogram::new(),
            last_core_step_ns: 0,
            last_io: IoSplit::default(),
            last_got_chunk: false,
            inputs_early: false,
            chunk_waiting: false,
            last_inputs_early: false,
            early_inputs: true,
            wake_histogram: RunHistogram::new(),
            counters: LoopCounters::default(),
            panic_after_cycles: None,
            pacing: Pacing::Timer,
            warm_up_ns: 0,
            spin_ns: 0,
            scratch,
        })
    }

    /// Fault drill: the loop body panics once `cycles` cycles ran (`rt-loop
    /// --drill-panic-after-cycles`), to show what a bug in the loop does to the arm: the
    /// unwinding stops the servo program and finishes the recording.
    pub fn set_panic_after_cycles(&mut self, cycles: Option<u64>) {
        self.panic_after_cycles = cycles;
    }

    /// Chooses what starts a cycle; returns the pacing in effect: [`Pacing::Robot`] needs a
    /// link that can be waited on ([`RobotLink::paces`]), others keep the timer.
    pub fn set_pacing(&mut self, pacing: Pacing) -> Pacing {
        self.pacing = match pacing {
            Pacing::Robot if self.link.paces() => Pacing::Robot,
            _ => Pacing::Timer,
        };
        self.pacing
    }

    /// Whether the polling window reads the nudge socket and the chunk port between its
    /// polls for the state (the default) or leaves them to the cycle (for comparisons: the
    /// window's polls are then shorter, the cycle longer).
    pub fn set_early_inputs(&mut self, early: bool) {
        self.early_inputs = early;
    }

    /// Warms the core `lead_us` before every cycle is due (0: never); see
    /// [`crate::rt_setup::RtConfig::warm_up_us`].
    pub fn set_warm_up(&mut self, lead_us: u32) {
        self.warm_up_ns = u64::from(lead_us) * 1_000;
    }

    /// Robot pacing: polls the link for the state from `window_us` before it is due until
    /// it comes or as long after (then sleeps on it), yielding the CPU between polls
    /// (`rt.spin_us`; 0: sleeps throughout).
    pub fn set_spin(&mut self, window_us: u32) {
        self.spin_ns = u64::from(window_us) * 1_000;
    }

    /// What starts a cycle.
    pub fn pacing(&self) -> Pacing {
        self.pacing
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
        let t_state = monotonic_now_ns();
        match self.link.poll_state(&mut self.state) {
            Ok(_) => {}
            Err(_) => self.counters.link_errors += 1,
        }
        let t_nudge = monotonic_now_ns();
        let early = std::mem::take(&mut self.inputs_early);
        if !early {
            self.poll_nudges(now_ns);
        }
        let t_chunk = monotonic_now_ns();
        if !early {
            self.poll_chunk();
        }
        let got_chunk = std::mem::take(&mut self.chunk_waiting);
        self.last_got_chunk = got_chunk;
        self.last_inputs_early = early;
        let feedback = feedback_of(&self.state);
        let step_start = monotonic_now_ns();
        let out = self.core.step(&CycleInput {
            now_ns,
            robot: &feedback,
            nudge: self.intake.latest(),
            chunk: got_chunk.then_some(&self.chunk),
        });
        let step_end = monotonic_now_ns();
        self.last_core_step_ns = step_end - step_start;
        // Idle too: a link whose controller wants a command every cycle (RTDE's servo program
        // and its watchdog) sends a hold now, in this controller cycle, not before the next
        // cycle's own command (which would give that controller cycle two).
        if self.link.send(&out.command).is_err() {
            self.counters.link_errors += 1;
        }
        let t_publish = monotonic_now_ns();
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
        self.last_io = IoSplit {
            state_ns: t_nudge - t_state,
            nudge_ns: t_chunk - t_nudge,
            chunk_ns: step_start - t_chunk,
            send_ns: t_publish - step_end,
            publish_ns: monotonic_now_ns() - t_publish,
        };
        out
    }

    /// Takes the nudge socket's waiting datagrams into the intake, stamped `now_ns`.
    fn poll_nudges(&mut self, now_ns: u64) {
        if let Some(n) = self.nudge.as_mut() {
            n.poll(&mut self.intake, now_ns);
        }
    }

    /// Takes a chunk from its port into `chunk` unless one is already waiting there for the
    /// core (a second chunk stays in the port for the next cycle).
    fn poll_chunk(&mut self) {
        if self.chunk_waiting {
            return;
        }
        let got = self
            .ports
            .as_mut()
            .is_some_and(|p| p.receive_chunk(&mut self.chunk));
        if got {
            self.counters.chunks_received += 1;
            self.chunk_waiting = true;
        }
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

    /// Runs cycles at 125 Hz until the core stops (or `stop` is raised, which stops the robot
    /// safely first); returns why it stopped. The pacing ([`Self::set_pacing`]) says what
    /// starts each cycle.
    pub fn run(&mut self, stop: &AtomicBool) -> StopReason {
        self.run_observed(stop, |_| {})
    }

    /// [`Self::run`], calling `observe` with every cycle's [`CycleTiming`] (for benchmarks;
    /// it must not allocate on a real-time run).
    ///
    /// Timer pacing: the wake-up latency is how late the thread woke after its
    /// CLOCK_MONOTONIC deadline (what cyclictest measures). Robot pacing: how long after the
    /// kernel received the state package the thread ran (the same path: an interrupt, a
    /// wake-up, a context switch); a cycle that timed out waiting is measured from its
    /// timeout. A deadline miss is a cycle that finished more than a period after its
    /// deadline (timer) or after its state arrived (robot).
    pub fn run_observed(
        &mut self,
        stop: &AtomicBool,
        mut observe: impl FnMut(CycleTiming),
    ) -> StopReason {
        let mut deadline = monotonic_now_ns() + CONTROL_PERIOD_NS;
        let mut last_rx = self.link.last_receive_ns();
        loop {
            let (wake, timed_out) = self.wait_for_cycle(deadline);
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
            // The instant this cycle was due: the timer's deadline, or the state's arrival.
            let due = match self.pacing {
                Pacing::Timer => deadline,
                Pacing::Robot => {
                    let rx = self.link.last_receive_ns();
                    let fresh = rx.filter(|&t| Some(t) != last_rx && t <= wake);
                    last_rx = rx;
                    match fresh {
                        Some(t) if !timed_out => t,
                        _ => deadline + ROBOT_WAIT_GRACE_NS,
                    }
                }
            };
            let latency = wake.saturating_sub(due);
            self.wake_latency.push(latency);
            self.wake_histogram.push(latency);
            self.compute.push(done - wake);
            self.compute_histogram.push(done - wake);
            self.core_step_histogram.push(self.last_core_step_ns);
            observe(CycleTiming {
                wake_latency_ns: latency,
                compute_ns: done - wake,
                core_step_ns: self.last_core_step_ns,
                io: self.last_io,
                chunk: self.last_got_chunk,
                inputs_early: self.last_inputs_early,
            });
            if done > due + CONTROL_PERIOD_NS {
                self.counters.deadline_misses += 1;
            }
            if out.state == LoopState::Stopped {
                return out.stop_reason.unwrap_or(StopReason::Requested);
            }
            deadline = match self.pacing {
                // The next state is due a period after this one arrived.
                Pacing::Robot => due.min(wake) + CONTROL_PERIOD_NS,
                Pacing::Timer => {
                    let mut next = deadline + CONTROL_PERIOD_NS;
                    if next + CONTROL_PERIOD_NS < done {
                        // Overran by more than a period: skip the missed slots instead of
                        // bursting.
                        next = done - (done - next) % CONTROL_PERIOD_NS + CONTROL_PERIOD_NS;
                    }
                    next
                }
            };
        }
    }
}

/// How long after a state was due a robot-paced loop runs a cycle without it: one period,
/// so a state package late by less than a cycle costs nothing (the cycle runs when it
/// comes, one command per controller cycle), and a silent controller still gets cycles (and
/// the state watchdog its chance to stop the loop).
pub const ROBOT_WAIT_GRACE_NS: u64 = CONTROL_PERIOD_NS;
