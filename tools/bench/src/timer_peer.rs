//! The peer of rt-loop's timer pacing: a 125 Hz loop paced the way ur_rtde's
//! `initPeriod`/`waitPeriod` pace a user's control loop. Each cycle's period counts from that
//! cycle's own start (`initPeriod` is "now"), and the wait sleeps in 1 ms steps while more
//! than its running estimate of a sleep's overshoot remains, then spins on the clock until
//! the period has passed. rt-loop instead sleeps once, with `clock_nanosleep` on an absolute
//! deadline.
//!
//! Measured at the same priority, CPU and load as [`crate::loop_run`]: how late each cycle
//! starts against its due time, and the share of a CPU the pacing takes.

use std::time::Duration;

use crate::jitter::{CpuLoad, LatencySummary, thread_cpu_ns};
use crate::loop_run::LoopBenchConfig;
use shm_types::dims::CONTROL_PERIOD_NS;

/// What the peer loop measured.
#[derive(Clone, Copy, Debug)]
pub struct PeerFigures {
    /// How late each cycle started against its due time (its previous start plus the period).
    pub lateness: LatencySummary,
    /// CPU time of the loop's thread over the run's wall time.
    pub cpu_share: f64,
    /// Cycles run.
    pub cycles: u64,
}

/// Runs the peer loop for `cfg.duration` at `cfg`'s priority and CPU, with `cfg`'s load on
/// the other core, in a thread of its own.
pub fn run(cfg: &LoopBenchConfig) -> anyhow::Result<PeerFigures> {
    let cfg = cfg.clone();
    std::thread::Builder::new()
        .name("timer-peer".into())
        .spawn(move || run_here(&cfg))?
        .join()
        .map_err(|_| anyhow::anyhow!("the peer loop's thread panicked"))
}

fn run_here(cfg: &LoopBenchConfig) -> PeerFigures {
    let _load =
        (cfg.load_threads > 0).then(|| CpuLoad::start(cfg.load_threads, Some(cfg.load_cpu)));
    crate::loop_run::apply_rt(cfg);
    let period = CONTROL_PERIOD_NS;
    let n = (cfg.duration.as_nanos() / u128::from(period)) as usize;
    let mut late: Vec<u32> = Vec::with_capacity(n);
    let mut sleeper = PreciseSleep::new();
    let cpu0 = thread_cpu_ns();
    let wall0 = now_ns();
    let mut due = now_ns();
    for _ in 0..n {
        let start = now_ns(); // initPeriod
        late.push(start.saturating_sub(due).min(u64::from(u32::MAX)) as u32);
        // waitPeriod(start): the rest of one period from this cycle's own start.
        let spent = now_ns() - start;
        if spent < period {
            sleeper.sleep(period - spent);
        }
        due = start + period;
    }
    let wall = now_ns() - wall0;
    let cpu = thread_cpu_ns() - cpu0;
    PeerFigures {
        lateness: LatencySummary::from_ns(&mut late, period),
        cpu_share: cpu as f64 / wall.max(1) as f64,
        cycles: n as u64,
    }
}

/// Sleeps in 1 ms steps while more than the estimated overshoot of one (mean plus one
/// standard deviation, updated after every step) remains, then spins on the clock.
struct PreciseSleep {
    estimate_ns: f64,
    mean_ns: f64,
    m2: f64,
    count: u64,
}

impl PreciseSleep {
    fn new() -> Self {
        Self {
            estimate_ns: 5e6,
            mean_ns: 5e6,
            m2: 0.0,
            count: 1,
        }
    }

    fn sleep(&mut self, ns: u64) {
        let end = now_ns() + ns;
        loop {
            let left = end.saturating_sub(now_ns()) as f64;
            if left <= self.estimate_ns {
                break;
            }
            let t0 = now_ns();
            std::thread::sleep(Duration::from_millis(1));
            let observed = (now_ns() - t0) as f64;
            // Welford's running mean and variance of one step's real length.
            self.count += 1;
            let delta = observed - self.mean_ns;
            self.mean_ns += delta / self.count as f64;
            self.m2 += delta * (observed - self.mean_ns);
            let sd = (self.m2 / (self.count - 1) as f64).sqrt();
            self.estimate_ns = self.mean_ns + sd;
        }
        while now_ns() < end {
            std::hint::spin_loop();
        }
    }
}

fn now_ns() -> u64 {
    shm_types::clock::monotonic_now_ns()
}
