//! One run of the 125 Hz loop as the jitter benchmark measures it: the full process loop body
//! (robot link, nudge socket, chunk port, core, publishing, record queue) at SCHED_FIFO on one
//! CPU, the other core loaded, `cyclictest` beside it at the same priority, period and time.
//!
//! The robot side is [`ModelRobotLink`] (a first-order TCP tracker in process), or the UR10
//! simulator (`ur_sim`, started in process on free loopback ports) over the real RTDE link
//! (non-blocking receive, decode, encode, send every cycle). Chunks come from an in-process
//! stand-in answering `chunk_request` over iceoryx2.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::cycle_figures::{CycleFigures, Series};
use crate::jitter::{
    CpuLoad, LatencySummary, ModelRobotLink, parse_cyclictest, run_chunk_source, serve_chunks,
    spawn_cyclictest, thread_cpu_ns,
};
use rt_loop::control_core::CoreConfig;
use rt_loop::control_loop::{ControlLoop, LoopCounters};
use rt_loop::nudge_input::NudgeInput;
use rt_loop::ports::LoopPorts;
use rt_loop::recorder::{RecordSink, new_queue};
use rt_loop::robot_link::RobotLink;
use rt_loop::rt_setup::{Pacing, RtConfig, apply};
use rt_loop::rtde_link::RtdeLink;
use rtde::{RtdeClient, RtdeConfig};
use shm_types::dims::CONTROL_PERIOD_NS;
use ur_sim::command_timing::CommandTimingStats;
use ur_sim::{ServerConfig, UrSimServer};

/// How to run the loop.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopBenchConfig {
    /// Length of the run.
    pub duration: Duration,
    /// SCHED_FIFO priority of the loop and of cyclictest.
    pub priority: i32,
    /// CPU of the loop and of cyclictest.
    pub cpu: usize,
    /// CPU the load runs on (the other core).
    pub load_cpu: usize,
    /// Load threads (0: no load).
    pub load_threads: usize,
    /// Whether cyclictest runs beside the loop.
    pub cyclictest: bool,
    /// Drive the UR10 simulator over RTDE instead of the in-process robot model.
    pub sim: bool,
    /// What starts a cycle (`Robot` needs `sim`).
    pub pacing: Pacing,
    /// CPU of the simulator's controller thread (SCHED_FIFO, 10 below the loop); default: the
    /// load's CPU.
    pub sim_cpu: Option<usize>,
    /// The simulated controller's clock against the host's, ppm.
    pub sim_clock_ppm: f64,
    /// How long before a cycle is due the loop warms its core, µs (0: never).
    pub warm_up_us: u32,
    /// Robot pacing: how long before the state is due the loop polls for it, µs (0: never).
    pub spin_us: u32,
    /// Whether the polling window also reads the nudge socket and the chunk port.
    pub early_inputs: bool,
}

impl Default for LoopBenchConfig {
    fn default() -> Self {
        Self {
            duration: Duration::from_secs(60),
            priority: 80,
            cpu: 0,
            load_cpu: 1,
            load_threads: 1,
            cyclictest: true,
            sim: false,
            pacing: Pacing::Timer,
            sim_cpu: None,
            sim_clock_ppm: 50.0,
            warm_up_us: rt_loop::rt_setup::DEFAULT_WARM_UP_US,
            spin_us: rt_loop::rt_setup::DEFAULT_SPIN_US,
            early_inputs: true,
        }
    }
}

/// What one run measured.
#[derive(Clone, Debug)]
pub struct LoopFigures {
    /// The cycles' timings.
    pub cycles: CycleFigures,
    /// The loop's counters.
    pub counters: LoopCounters,
    /// The pacing the loop ran with.
    pub pacing: Pacing,
    /// Envelope clamps.
    pub clamps: u64,
    /// Chunks the stand-in answered.
    pub answered: u64,
    /// Records drained from the record queue.
    pub records: u64,
    /// CPU time of the loop's thread over the run's wall time.
    pub cpu_share: f64,
    /// The simulator's per-controller-cycle command timing (with `sim`).
    pub timing: Option<CommandTimingStats>,
    /// cyclictest's latency over the same time, when it ran; `Err` says why not.
    pub cyclictest: Result<LatencySummary, String>,
}

/// Runs the loop as configured, in a thread of its own (which takes the real-time priority,
/// the CPU and the memory lock: the caller's thread keeps its own), and returns what it
/// measured. Progress goes to stderr.
pub fn run(cfg: &LoopBenchConfig) -> anyhow::Result<LoopFigures> {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("rt-loop".into())
            .spawn_scoped(s, || run_here(cfg))?
            .join()
            .map_err(|_| anyhow::anyhow!("the loop's thread panicked"))?
    })
}

/// [`run`] on the calling thread.
fn run_here(cfg: &LoopBenchConfig) -> anyhow::Result<LoopFigures> {
    let prefix = format!("bench-loop-{}-{}", std::process::id(), next_run());
    let stop_source = Arc::new(AtomicBool::new(false));
    let latency = Duration::from_millis(60);
    if cfg.sim {
        let server = UrSimServer::start(ServerConfig {
            tick_priority: (cfg.priority - 10).max(1),
            tick_cpu: cfg.sim_cpu.unwrap_or(cfg.load_cpu) as i32,
            clock_ppm: cfg.sim_clock_ppm,
            ..ServerConfig::ephemeral()
        })?;
        let a = server.addrs();
        let client = RtdeClient::connect(&RtdeConfig {
            host: a.rtde.ip().to_string(),
            rtde_port: a.rtde.port(),
            script_port: a.primary.port(),
            ..RtdeConfig::default()
        })
        .map_err(|e| anyhow::anyhow!("simulator RTDE set-up: {e}"))?;
        let link = RtdeLink::new(client).map_err(|e| anyhow::anyhow!("simulator state: {e}"))?;
        let start = shm_types::Pose::from_rtde(&link.sample().actual_tcp_pose);
        let source = {
            let (p, s) = (prefix.clone(), stop_source.clone());
            std::thread::Builder::new()
                .name("chunk-source".into())
                .spawn(move || {
                    let t0 = shm_types::clock::monotonic_now_ns();
                    let answer = AtomicBool::new(true);
                    serve_chunks(&p, latency, &s, &answer, |t_ns| {
                        let t = t_ns.saturating_sub(t0) as f64 * 1e-9;
                        let w = 0.3;
                        let d = nalgebra::Vector3::new(
                            0.05 * (w * t).sin(),
                            0.05 * ((w * t).cos() - 1.0),
                            0.0,
                        );
                        shm_types::Action::new(
                            shm_types::Pose::new(start.position + d, start.rotation),
                            1.0,
                        )
                    })
                })?
        };
        eprintln!("bench: robot = UR10 simulator over RTDE at {}", a.rtde);
        measure(cfg, &prefix, link, source, stop_source, Some(&server))
    } else {
        anyhow::ensure!(
            cfg.pacing == Pacing::Timer,
            "robot pacing needs the simulator"
        );
        let source = {
            let (p, s) = (prefix.clone(), stop_source.clone());
            std::thread::Builder::new()
                .name("chunk-source".into())
                .spawn(move || run_chunk_source(&p, [0.45, -0.15, 0.35], latency, s))?
        };
        let start_pose = [0.45, -0.15, 0.35, std::f64::consts::PI, 0.0, 0.0];
        eprintln!("bench: robot = in-process first-order model");
        measure(
            cfg,
            &prefix,
            ModelRobotLink::new(start_pose, 0.03),
            source,
            stop_source,
            None,
        )
    }
}

/// A number per run of this process, so that two runs never share a bus prefix.
fn next_run() -> u64 {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    RUNS.fetch_add(1, Ordering::Relaxed)
}

/// Runs the loop on `link` for the configured time.
fn measure<L: RobotLink>(
    cfg: &LoopBenchConfig,
    prefix: &str,
    link: L,
    source: std::thread::JoinHandle<anyhow::Result<u64>>,
    stop_source: Arc<AtomicBool>,
    sim: Option<&UrSimServer>,
) -> anyhow::Result<LoopFigures> {
    let ports = LoopPorts::open(prefix)?;
    let nudge = NudgeInput::bind("127.0.0.1:0".parse()?)?;
    let mut queue = new_queue();
    let (producer, mut consumer) = queue.split();
    let cycles = (cfg.duration.as_nanos() / u128::from(CONTROL_PERIOD_NS)) as usize + 1_000;
    let mut series = Series::with_capacity(cycles);
    let mut lp = ControlLoop::new(
        CoreConfig::default(),
        link,
        Some(ports),
        Some(nudge),
        Some(RecordSink::new(producer)),
        1,
        2_000_000_000,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let pacing = lp.set_pacing(cfg.pacing);
    lp.set_warm_up(cfg.warm_up_us);
    lp.set_spin(cfg.spin_us);
    lp.set_early_inputs(cfg.early_inputs);
    let _load =
        (cfg.load_threads > 0).then(|| CpuLoad::start(cfg.load_threads, Some(cfg.load_cpu)));
    announce(cfg, pacing);
    let cyclictest = start_cyclictest(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let timer = stop_after(stop.clone(), cfg.duration);
    let (records, cpu_share) = std::thread::scope(|scope| {
        let done = Arc::new(AtomicBool::new(false));
        let d = done.clone();
        let drainer = std::thread::Builder::new()
            .name("record-drain".into())
            .spawn_scoped(scope, move || {
                drain_records(&d, || consumer.dequeue().is_some())
            })
            .expect("spawn record-drain thread");
        apply_rt(cfg);
        let (cpu0, wall0) = (thread_cpu_ns(), shm_types::clock::monotonic_now_ns());
        let reason = lp.run_observed(&stop, |t| {
            // The simulator's figures start once the loop's own pacing settled (the set-up
            // fed the servo program from another phase).
            if series.len() == 10
                && let Some(s) = sim
            {
                s.reset_command_timing();
            }
            series.push(&t);
        });
        let cpu = thread_cpu_ns() - cpu0;
        let wall = shm_types::clock::monotonic_now_ns() - wall0;
        done.store(true, Ordering::Relaxed);
        eprintln!("bench: loop stopped: {reason:?}");
        (drainer.join().unwrap_or(0), cpu as f64 / wall.max(1) as f64)
    });
    // Before the link ends its session: the timing of the run, not of the stop.
    let timing = sim.map(UrSimServer::command_timing);
    timer.join().ok();
    stop_source.store(true, Ordering::Relaxed);
    let answered = source
        .join()
        .map_err(|_| anyhow::anyhow!("chunk source panicked"))??;
    let cyclictest = cyclictest.and_then(finish_cyclictest);
    Ok(LoopFigures {
        cycles: series.summaries(),
        counters: lp.counters,
        pacing: lp.pacing(),
        clamps: lp.core().envelope().clamps,
        answered,
        records,
        cpu_share,
        timing,
        cyclictest,
    })
}

/// Says on stderr how the loop runs.
fn announce(cfg: &LoopBenchConfig, pacing: Pacing) {
    eprintln!(
        "bench: loop {:.0} s at 125 Hz, {pacing:?} pacing, priority {}, CPU {}, load {} thread(s) on CPU {}, warm-up {} µs, polling window {} µs{}",
        cfg.duration.as_secs_f64(),
        cfg.priority,
        cfg.cpu,
        cfg.load_threads,
        cfg.load_cpu,
        cfg.warm_up_us,
        cfg.spin_us,
        if cfg.early_inputs {
            ""
        } else {
            " (the other inputs left to the cycle)"
        }
    );
}

/// cyclictest at the loop's priority, CPU and period for the run's length, when asked for;
/// `Err` says why it does not run.
fn start_cyclictest(cfg: &LoopBenchConfig) -> Result<std::process::Child, String> {
    if !cfg.cyclictest {
        return Err("not asked for".to_owned());
    }
    spawn_cyclictest(
        cfg.priority,
        Some(cfg.cpu),
        CONTROL_PERIOD_NS / 1000,
        cfg.duration.as_secs().max(1),
        10_000,
    )
    .map_err(|e| format!("cyclictest not started ({e}); install rt-tests"))
}

/// Waits for cyclictest and reads its latency summary.
fn finish_cyclictest(child: std::process::Child) -> Result<LatencySummary, String> {
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    parse_cyclictest(
        &String::from_utf8_lossy(&out.stdout),
        CONTROL_PERIOD_NS / 1000,
    )
    .map_err(|e| {
        format!(
            "cyclictest output unreadable: {e}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// A thread that sets `stop` after `d`.
fn stop_after(stop: Arc<AtomicBool>, d: Duration) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("stop-timer".into())
        .spawn(move || {
            std::thread::sleep(d);
            stop.store(true, Ordering::Relaxed);
        })
        .expect("spawn stop-timer thread")
}

/// Empties the record queue (`take_one` takes one item out, false when it is empty) every
/// 20 ms until `done`; the number of records taken.
fn drain_records(done: &AtomicBool, mut take_one: impl FnMut() -> bool) -> u64 {
    let mut n = 0u64;
    while !done.load(Ordering::Relaxed) {
        while take_one() {
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    n
}

/// Puts this thread at the loop's priority and CPU, memory locked and stack prefaulted; prints
/// what was set.
pub(crate) fn apply_rt(cfg: &LoopBenchConfig) {
    let rt = apply(&RtConfig {
        priority: cfg.priority,
        cpu: cfg.cpu as i32,
        lock_memory: true,
        prefault_stack_kib: 256,
        ..RtConfig::default()
    });
    for line in rt.lines() {
        eprintln!("{line}");
    }
}
