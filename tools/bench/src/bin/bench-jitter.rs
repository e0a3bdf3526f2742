//! Jitter benchmark of the 125 Hz loop: the full process loop body (robot link, nudge socket,
//! chunk port, core, publishing, record queue) paced by absolute-deadline sleeps at SCHED_FIFO,
//! with the other core loaded, next to `cyclictest` at the same priority, period and time.
//! Prints wake-up latency and cycle compute percentiles and deadline misses.
//!
//! The robot side is `bench::jitter::ModelRobotLink` (a first-order TCP tracker in
//! process), or with `--sim` the UR10 simulator (`ur_sim`, started in process on free
//! loopback ports) over the real RTDE link (`rt_loop::rtde_link::RtdeLink`: non-blocking
//! receive, decode, encode, send every cycle). Chunks come from an in-process stand-in
//! answering `chunk_request` over iceoryx2.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bench::jitter::{
    CpuLoad, LatencySummary, ModelRobotLink, TABLE_HEADER, parse_cyclictest, run_chunk_source,
    serve_chunks, spawn_cyclictest,
};
use clap::Parser;
use rt_loop::control_core::CoreConfig;
use rt_loop::control_loop::ControlLoop;
use rt_loop::nudge_input::NudgeInput;
use rt_loop::ports::LoopPorts;
use rt_loop::recorder::{RecordSink, new_queue};
use rt_loop::robot_link::RobotLink;
use rt_loop::rt_setup::{Pacing, RtConfig, apply};
use rt_loop::rtde_link::RtdeLink;
use rtde::{RtdeClient, RtdeConfig};
use shm_types::dims::CONTROL_PERIOD_NS;
use ur_sim::{ServerConfig, UrSimServer};

/// Measure the loop's wake-up jitter and compute time next to cyclictest.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// Length of the run, s.
    #[arg(long, default_value_t = 60)]
    duration_s: u64,
    /// SCHED_FIFO priority of the loop and of cyclictest.
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// CPU of the loop and of cyclictest.
    #[arg(long, default_value_t = 0)]
    cpu: usize,
    /// CPU the load runs on (the other core).
    #[arg(long, default_value_t = 1)]
    load_cpu: usize,
    /// Load threads (0: no load).
    #[arg(long, default_value_t = 1)]
    load_threads: usize,
    /// Run without cyclictest.
    #[arg(long)]
    no_cyclictest: bool,
    /// Drive the UR10 simulator over RTDE instead of the in-process robot model.
    #[arg(long)]
    sim: bool,
    /// What starts a cycle (`robot` needs `--sim`: the loop waits for the simulator's state
    /// package).
    #[arg(long, value_enum, default_value = "timer")]
    pacing: Pacing,
    /// CPU of the simulator's controller thread (SCHED_FIFO, 10 below the loop); with
    /// `--sim`. Default: the load's CPU, the other core.
    #[arg(long)]
    sim_cpu: Option<usize>,
    /// The simulated controller's clock against the host's, ppm (a crystal's tens of ppm:
    /// without it a timer-paced loop would keep one phase against the controller forever).
    #[arg(long, default_value_t = 50.0, allow_negative_numbers = true)]
    sim_clock_ppm: f64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let prefix = format!("bench-jitter-{}", std::process::id());
    let stop_source = Arc::new(AtomicBool::new(false));
    let latency = Duration::from_millis(60);
    if cli.sim {
        let server = UrSimServer::start(ServerConfig {
            tick_priority: (cli.priority - 10).max(1),
            tick_cpu: cli.sim_cpu.unwrap_or(cli.load_cpu) as i32,
            clock_ppm: cli.sim_clock_ppm,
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
        let start = link.sample().actual_tcp_pose;
        let start = shm_types::Pose::from_rtde(&start);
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
        eprintln!(
            "bench-jitter: robot = UR10 simulator over RTDE at {}",
            a.rtde
        );
        measure(&cli, &prefix, link, source, stop_source, Some(&server))
    } else {
        let source = {
            let (p, s) = (prefix.clone(), stop_source.clone());
            std::thread::Builder::new()
                .name("chunk-source".into())
                .spawn(move || run_chunk_source(&p, [0.45, -0.15, 0.35], latency, s))?
        };
        let start_pose = [0.45, -0.15, 0.35, std::f64::consts::PI, 0.0, 0.0];
        eprintln!("bench-jitter: robot = in-process first-order model");
        measure(
            &cli,
            &prefix,
            ModelRobotLink::new(start_pose, 0.03),
            source,
            stop_source,
            None,
        )
    }
}

/// Runs the loop on `link` for the configured time and prints the figures.
fn measure<L: RobotLink>(
    cli: &Cli,
    prefix: &str,
    link: L,
    source: std::thread::JoinHandle<anyhow::Result<u64>>,
    stop_source: Arc<AtomicBool>,
    sim: Option<&UrSimServer>,
) -> anyhow::Result<()> {
    let ports = LoopPorts::open(prefix)?;
    let nudge = NudgeInput::bind("127.0.0.1:0".parse()?)?;
    let mut queue = new_queue();
    let (producer, mut consumer) = queue.split();
    let cycles = (cli.duration_s * 1_000_000_000 / CONTROL_PERIOD_NS) as usize + 1_000;
    let mut wake: Vec<u32> = Vec::with_capacity(cycles);
    let mut compute: Vec<u32> = Vec::with_capacity(cycles);
    let mut core_step: Vec<u32> = Vec::with_capacity(cycles);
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
    let pacing = lp.set_pacing(cli.pacing);
    eprintln!("bench-jitter: pacing {pacing:?}");
    let _load =
        (cli.load_threads > 0).then(|| CpuLoad::start(cli.load_threads, Some(cli.load_cpu)));
    eprintln!(
        "bench-jitter: {} s at 125 Hz, priority {}, CPU {}, load {} thread(s) on CPU {}",
        cli.duration_s, cli.priority, cli.cpu, cli.load_threads, cli.load_cpu
    );
    let cyclictest = start_cyclictest(cli);
    let stop = Arc::new(AtomicBool::new(false));
    let timer = stop_after(stop.clone(), Duration::from_secs(cli.duration_s));
    let drain = std::thread::scope(|scope| {
        let done = Arc::new(AtomicBool::new(false));
        let d = done.clone();
        let drainer = std::thread::Builder::new()
            .name("record-drain".into())
            .spawn_scoped(scope, move || {
                drain_records(&d, || consumer.dequeue().is_some())
            })
            .expect("spawn record-drain thread");
        apply_rt(cli);
        let reason = lp.run_observed(&stop, |t| {
            // The simulator's figures start once the loop's own pacing settled (the set-up
            // fed the servo program from another phase).
            if wake.len() == 10
                && let Some(s) = sim
            {
                s.reset_command_timing();
            }
            if wake.len() < wake.capacity() {
                wake.push(t.wake_latency_ns.min(u32::MAX as u64) as u32);
                compute.push(t.compute_ns.min(u32::MAX as u64) as u32);
                core_step.push(t.core_step_ns.min(u32::MAX as u64) as u32);
            }
        });
        done.store(true, Ordering::Relaxed);
        eprintln!("bench-jitter: loop stopped: {reason:?}");
        drainer.join().unwrap_or(0)
    });
    // Before the link ends its session: the timing of the run, not of the stop.
    let timing = sim.map(UrSimServer::command_timing);
    timer.join().ok();
    stop_source.store(true, Ordering::Relaxed);
    let answered = source
        .join()
        .map_err(|_| anyhow::anyhow!("chunk source panicked"))??;
    let figures = RunFigures {
        counters: lp.counters,
        pacing: lp.pacing(),
        clamps: lp.core().envelope().clamps,
        answered,
        records: drain,
        timing,
    };
    print_figures(
        [&mut wake, &mut compute, &mut core_step],
        &figures,
        cyclictest,
    )
}

/// What a run counted besides its latencies.
struct RunFigures {
    counters: rt_loop::control_loop::LoopCounters,
    pacing: Pacing,
    clamps: u64,
    answered: u64,
    records: u64,
    timing: Option<ur_sim::command_timing::CommandTimingStats>,
}

/// Prints the run's table, its counters, the simulator's command timing and cyclictest's
/// figures beside the loop's.
fn print_figures(
    [wake, compute, core_step]: [&mut [u32]; 3],
    f: &RunFigures,
    cyclictest: Option<std::process::Child>,
) -> anyhow::Result<()> {
    let period = CONTROL_PERIOD_NS;
    let wake_s = LatencySummary::from_ns(wake, period);
    let compute_s = LatencySummary::from_ns(compute, period);
    let core_s = LatencySummary::from_ns(core_step, period);
    println!("{TABLE_HEADER}");
    println!("{}", wake_s.row("rt-loop wake-up latency"));
    println!("{}", compute_s.row("rt-loop whole cycle (core + IO)"));
    println!("{}", core_s.row("rt-loop core step (no IO)"));
    println!(
        "IO and bookkeeping around the core: p50 {:.1} µs",
        (compute_s.p50_us - core_s.p50_us).max(0.0)
    );
    let c = &f.counters;
    println!(
        "\nrt-loop: {} cycles, {} deadline misses (work done after the next period began), {} robot-paced cycles without a new state, {} chunks answered, {} records, {} envelope clamps",
        c.cycles, c.deadline_misses, c.state_timeouts, f.answered, f.records, f.clamps
    );
    if let Some(t) = &f.timing {
        println!(
            "simulator, per controller cycle of the run ({:?} pacing): {}",
            f.pacing,
            t.line()
        );
    }
    if let Some(child) = cyclictest {
        compare_with_cyclictest(child, &wake_s, &compute_s, c.deadline_misses)?;
    }
    Ok(())
}

/// cyclictest at the loop's priority, CPU and period for the run's length; `None` (with a
/// warning) when it is not wanted or could not start.
fn start_cyclictest(cli: &Cli) -> Option<std::process::Child> {
    if cli.no_cyclictest {
        return None;
    }
    match spawn_cyclictest(
        cli.priority,
        Some(cli.cpu),
        CONTROL_PERIOD_NS / 1000,
        cli.duration_s,
        10_000,
    ) {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("bench-jitter: WARNING: cyclictest not started ({e}); install rt-tests");
            None
        }
    }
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
fn apply_rt(cli: &Cli) {
    let rt = apply(&RtConfig {
        priority: cli.priority,
        cpu: cli.cpu as i32,
        lock_memory: true,
        prefault_stack_kib: 256,
        ..RtConfig::default()
    });
    for line in rt.lines() {
        eprintln!("{line}");
    }
}

/// Waits for cyclictest and prints its latency next to the loop's, with the targets.
fn compare_with_cyclictest(
    child: std::process::Child,
    wake_s: &LatencySummary,
    compute_s: &LatencySummary,
    deadline_misses: u64,
) -> anyhow::Result<()> {
    let out = child.wait_with_output()?;
    match parse_cyclictest(
        &String::from_utf8_lossy(&out.stdout),
        CONTROL_PERIOD_NS / 1000,
    ) {
        Ok(ct) => {
            println!("{TABLE_HEADER}");
            println!("{}", ct.row("cyclictest latency"));
            if ct.p99_us > 0.0 {
                println!(
                    "\nwake-up p99 ratio rt-loop / cyclictest: {:.2} (target ≤ 1.5)",
                    wake_s.p99_us / ct.p99_us
                );
            }
            println!("compute p99: {:.1} µs (target < 50 µs)", compute_s.p99_us);
            println!(
                "deadline misses: rt-loop {}, cyclictest samples over 8 ms {}",
                deadline_misses, ct.misses
            );
        }
        Err(e) => eprintln!(
            "bench-jitter: cyclictest output unreadable: {e}\n{}",
            String::from_utf8_lossy(&out.stderr)
        ),
    }
    Ok(())
}
