//! `cyclictest` beside the live story: started with rt-loop's priority (SCHED_FIFO 80) and
//! period (8 ms), memory locked, for as long as the story runs, then stopped with SIGINT and
//! its histogram read. It sleeps and wakes exactly as rt-loop does, under the same load (the
//! simulator, the camera, inference, the trainer), so its wake-up latency is what the machine
//! allows; rt-loop's own whole-run p99 is held against it in the report.

use rt_loop::cyclictest::{LatencySummary, parse_cyclictest, spawn_cyclictest};
use std::process::Child;

/// rt-loop's period, µs.
pub const PERIOD_US: u64 = shm_types::dims::CONTROL_PERIOD_NS / 1_000;

/// The SCHED_FIFO priority the demo's rt-loop runs at (its default `rt.priority`).
pub fn priority() -> i32 {
    rt_loop::rt_setup::RtConfig::default().priority
}

/// A cyclictest running beside the story, or why none runs.
pub enum ReferenceLatency {
    /// Running.
    Running(Child),
    /// Not started (not root, not installed); the reason.
    NotStarted(String),
}

impl ReferenceLatency {
    /// Starts cyclictest for at most `max_s` seconds (it is stopped earlier by [`Self::finish`]).
    pub fn start(max_s: u64) -> Self {
        // SAFETY: geteuid has no preconditions and cannot fail.
        if unsafe { libc::geteuid() } != 0 {
            return Self::NotStarted("not root: SCHED_FIFO needs root".into());
        }
        match spawn_cyclictest(priority(), None, PERIOD_US, max_s, 20_000) {
            Ok(c) => Self::Running(c),
            Err(e) => Self::NotStarted(format!(
                "cyclictest could not start ({e}); it comes with rt-tests"
            )),
        }
    }

    /// Stops it and reads its histogram: the whole-run summary (deadline: one period).
    pub fn finish(self) -> Result<LatencySummary, String> {
        let child = match self {
            Self::Running(c) => c,
            Self::NotStarted(why) => return Err(why),
        };
        if let Ok(pid) = i32::try_from(child.id()) {
            // SAFETY: kill(2) on our own child's pid; SIGINT makes cyclictest print and exit.
            unsafe {
                libc::kill(pid, libc::SIGINT);
            }
        }
        // Its histogram (one line per µs bucket) is larger than a pipe holds: read while it
        // finishes writing, or it blocks on the full pipe and never exits.
        let out = child
            .wait_with_output()
            .map_err(|e| format!("cyclictest: {e}"))?;
        parse_cyclictest(&String::from_utf8_lossy(&out.stdout), PERIOD_US)
    }
}
