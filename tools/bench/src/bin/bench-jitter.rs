//! Jitter benchmark of the 125 Hz loop: the full process loop body (robot link, nudge socket,
//! chunk port, core, publishing, record queue) paced by absolute-deadline sleeps at SCHED_FIFO,
//! with the other core loaded, next to `cyclictest` at the same priority, period and time.
//! Prints wake-up latency and cycle compute percentiles and deadline misses.
//!
//! The robot side is `bench::jitter::ModelRobotLink` (a first-order TCP tracker in
//! process), or with `--sim` the UR10 simulator over the real RTDE link; the run itself is
//! `bench::loop_run`.

use std::time::Duration;

use bench::jitter::TABLE_HEADER;
use bench::loop_run::{LoopBenchConfig, LoopFigures, run};
use clap::Parser;
use rt_loop::rt_setup::Pacing;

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
    /// How long before a cycle is due the loop warms its core, µs (0: never, the cold
    /// step after 8 ms asleep).
    #[arg(long, default_value_t = rt_loop::rt_setup::DEFAULT_WARM_UP_US)]
    warm_up_us: u32,
    /// Robot pacing: how long before the state is due the loop polls for it instead of
    /// sleeping, µs (0: it sleeps throughout, woken by the kernel).
    #[arg(long, default_value_t = rt_loop::rt_setup::DEFAULT_SPIN_US)]
    spin_us: u32,
    /// Leave the nudge socket and the chunk port to the cycle instead of reading them
    /// between the window's polls (for comparison).
    #[arg(long)]
    inputs_in_cycle: bool,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    anyhow::ensure!(
        cli.sim || cli.pacing == Pacing::Timer,
        "--pacing robot needs --sim"
    );
    let f = run(&LoopBenchConfig {
        duration: Duration::from_secs(cli.duration_s),
        priority: cli.priority,
        cpu: cli.cpu,
        load_cpu: cli.load_cpu,
        load_threads: cli.load_threads,
        cyclictest: !cli.no_cyclictest,
        sim: cli.sim,
        pacing: cli.pacing,
        sim_cpu: cli.sim_cpu,
        sim_clock_ppm: cli.sim_clock_ppm,
        warm_up_us: cli.warm_up_us,
        spin_us: cli.spin_us,
        early_inputs: !cli.inputs_in_cycle,
    })?;
    print_figures(&f, !cli.no_cyclictest);
    Ok(())
}

/// Prints the run's table, its counters, the simulator's command timing and cyclictest's
/// figures beside the loop's, with the targets.
fn print_figures(f: &LoopFigures, cyclictest_asked: bool) {
    println!("{TABLE_HEADER}");
    println!("{}", f.cycles.wake.row("rt-loop wake-up latency"));
    println!("{}", f.cycles.cycle.row("rt-loop whole cycle (core + IO)"));
    println!("{}", f.cycles.core_step.row("rt-loop core step (no IO)"));
    for row in f.cycles.part_rows("  ") {
        println!("{row}");
    }
    let c = &f.counters;
    println!(
        "\nrt-loop: {} cycles, {} deadline misses (work done after the next period began), {} robot-paced cycles without a new state, {} cycles with a warmed core, {} chunks answered, {} records, {} envelope clamps",
        c.cycles, c.deadline_misses, c.state_timeouts, c.warm_ups, f.answered, f.records, f.clamps
    );
    println!(
        "rt-loop: nudge socket and chunk port read in the polling window, before the state came, in {:.1} % of the cycles",
        100.0 * f.cycles.inputs_early
    );
    if let Some(t) = &f.timing {
        println!(
            "simulator, per controller cycle of the run ({:?} pacing): {}",
            f.pacing,
            t.line()
        );
    }
    match &f.cyclictest {
        Ok(ct) => {
            println!("{TABLE_HEADER}");
            println!("{}", ct.row("cyclictest latency"));
            if ct.p99_us > 0.0 {
                println!(
                    "\nwake-up p99 ratio rt-loop / cyclictest: {:.2} (target ≤ 1.1)",
                    f.cycles.wake.p99_us / ct.p99_us
                );
            }
            println!(
                "whole cycle p99: {:.1} µs (target < 30 µs); core step p99 {:.1} µs (target < 10 µs)",
                f.cycles.cycle.p99_us, f.cycles.core_step.p99_us
            );
            println!(
                "deadline misses: rt-loop {}, cyclictest samples over 8 ms {}",
                c.deadline_misses, ct.misses
            );
        }
        Err(e) if cyclictest_asked => eprintln!("bench-jitter: WARNING: {e}"),
        Err(_) => {}
    }
}
