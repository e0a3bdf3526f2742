//! How an rt-loop run ended, as its process reports it at exit: why it stopped, its counters,
//! how the commands followed the target, and its timing over the whole run.

use std::path::PathBuf;

use crate::command_stats::CommandStats;
use crate::control_core::StopReason;
use crate::rt_setup::Pacing;

/// How the run ended.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Why the loop stopped.
    pub reason: StopReason,
    /// Cycles run.
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// What started the cycles.
    pub pacing: Pacing,
    /// Robot-paced cycles that ran without a new state (none within two periods).
    pub state_timeouts: u64,
    /// Cycles whose core was warmed before they were due (`rt.warm_up_us`).
    pub warm_ups: u64,
    /// Envelope clamps.
    pub envelope_clamps: u64,
    /// How the commands followed the corrected target (cycles, clamps, largest distance).
    pub command: CommandStats,
    /// `[schedule] pace_fraction` (0: the chunk's rows on the wall clock).
    pub pace_fraction: f64,
    /// Cycles in which the chunk clock ran slower than the wall clock.
    pub paced_cycles: u64,
    /// How far the chunk clock was behind the wall clock at the end, ns.
    pub chunk_lag_ns: u64,
    /// Wake-up latency p99 over the run (5 µs resolution), ns.
    pub wake_p99_ns: u64,
    /// The core's `step` (no IO) p99 over the run (5 µs resolution), ns.
    pub core_step_p99_ns: u64,
    /// The whole cycle (core and IO) p99 over the run (5 µs resolution), ns.
    pub cycle_p99_ns: u64,
    /// Record items dropped.
    pub recorder_drops: u64,
    /// Nudge packets dropped.
    pub nudge_drops: u64,
    /// The episode file written, if any.
    pub episode: Option<PathBuf>,
}

impl RunSummary {
    /// Process exit code: 0 for a requested stop, 1 otherwise (the reason is printed).
    pub fn exit_code(&self) -> i32 {
        if self.reason == StopReason::Requested {
            0
        } else {
            1
        }
    }
}

/// Prints the summary of a run.
pub fn print_summary(s: &RunSummary) {
    eprintln!(
        "rt-loop: stopped ({:?}) after {} cycles: {} deadline misses, {} envelope clamps, {} record drops, {} nudge drops",
        s.reason, s.cycles, s.deadline_misses, s.envelope_clamps, s.recorder_drops, s.nudge_drops
    );
    let c = &s.command;
    eprintln!(
        "rt-loop: envelope clamped {} of {} commanded cycles ({:.2} %); largest distance from the corrected target {:.2} mm",
        c.clamped_cycles,
        c.servo_cycles,
        100.0 * c.clamped_share(),
        c.max_deviation_m * 1e3
    );
    if s.pace_fraction > 0.0 {
        eprintln!(
            "rt-loop: chunk clock paced to {:.2} of the envelope's speeds in {} of {} cycles, {:.2} s behind the wall clock at the end",
            s.pace_fraction,
            s.paced_cycles,
            s.cycles,
            s.chunk_lag_ns as f64 * 1e-9
        );
    }
    match s.pacing {
        Pacing::Timer => eprintln!(
            "rt-loop: wake-up latency p99 over the run {:.0} µs (from the timer's deadline)",
            s.wake_p99_ns as f64 / 1e3
        ),
        Pacing::Robot => eprintln!(
            "rt-loop: wake-up latency p99 over the run {:.0} µs (from the state package's arrival); {} cycles without a new state",
            s.wake_p99_ns as f64 / 1e3,
            s.state_timeouts
        ),
    }
    eprintln!(
        "rt-loop: cycle p99 over the run {:.0} µs, of which the core's step (no IO) p99 {:.0} µs; {} of {} cycles ran on a warmed core",
        s.cycle_p99_ns as f64 / 1e3,
        s.core_step_p99_ns as f64 / 1e3,
        s.warm_ups,
        s.cycles
    );
    if let Some(p) = &s.episode {
        eprintln!("rt-loop: episode {}", p.display());
    }
}
