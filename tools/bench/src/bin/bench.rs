//! The benchmarks in one table: each row a figure of ours against a peer or a bound measured
//! in the same run, in release, as root (SCHED_FIFO and locked memory; without them the loop
//! rows say so in its set-up lines).
//!
//! 1. The loop, robot-paced over the UR10 simulator: wake-up p99 against `cyclictest` beside
//!    it; its whole cycle and its core's step against their targets; the step against a run
//!    whose core is not warmed before each cycle.
//! 2. The loop, timer-paced: wake-up p99 against a loop paced as ur_rtde's
//!    `initPeriod`/`waitPeriod` pace one, at the same priority, CPU and load; the CPU each
//!    pacing takes.
//! 3. Chunk delivery over iceoryx2 against a Unix socket pair.
//! 4. Chunk inference (the production runner, one thread) against its FLOP bound.
//! 5. FlowCorrect's training against the retrain baseline's, same generated data.

use bench::fc_rt::{GenerateOptions, Method, MethodOptions, generate, run_method};
use bench::jitter::TABLE_HEADER;
use bench::loop_run::{LoopBenchConfig, LoopFigures, run as run_loop};
use clap::Parser;
use rt_loop::rt_setup::Pacing;
use std::path::PathBuf;
use std::time::Duration;

/// Every benchmark of the stack, one table of ratios measured in the same run.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Length of each loop run (robot-paced warmed and not, timer-paced, the ur_rtde-style
    /// peer), s.
    #[arg(long, default_value_t = 30)]
    loop_s: u64,
    /// Chunks timed for inference.
    #[arg(long, default_value_t = 300)]
    chunks: usize,
    /// Round trips timed per transport.
    #[arg(long, default_value_t = 5000)]
    round_trips: usize,
    /// The policy package whose chunk is timed.
    #[arg(long, default_value = "policies/pick-place/base")]
    policy: PathBuf,
    /// Retrain epochs (the paper's RT budget; `trainer retrain` defaults to fewer).
    #[arg(long, default_value_t = 500)]
    rt_epochs: usize,
    /// ONNX Runtime threads for FlowCorrect's trunk (faer and candle use every core).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Only these groups of rows (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    only: Vec<Group>,
}

/// A group of the table's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Group {
    /// The loop: robot-paced, timer-paced, the ur_rtde-style peer.
    Loop,
    /// Chunk delivery.
    Delivery,
    /// Chunk inference.
    Chunk,
    /// FlowCorrect against retraining.
    Training,
}

/// One row of the table.
struct Row {
    what: String,
    ours: String,
    other: String,
    ratio: f64,
    target: &'static str,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let mut rows = Vec::new();
    let on = |g: Group| a.only.is_empty() || a.only.contains(&g);
    if on(Group::Loop) {
        loop_rows(&a, &mut rows)?;
    }
    if on(Group::Delivery) {
        delivery_rows(&a, &mut rows)?;
    }
    if on(Group::Chunk) {
        chunk_rows(&a, &mut rows)?;
    }
    if on(Group::Training) {
        training_rows(&a, &mut rows)?;
    }
    print_table(&rows);
    Ok(())
}

/// The loop, robot-paced and timer-paced, and the ur_rtde-style peer.
fn loop_rows(a: &Args, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    let loop_cfg = LoopBenchConfig {
        duration: Duration::from_secs(a.loop_s),
        sim: true,
        ..LoopBenchConfig::default()
    };
    eprintln!("bench: 1/5 the loop, robot-paced");
    let robot = run_loop(&LoopBenchConfig {
        pacing: Pacing::Robot,
        ..loop_cfg.clone()
    })?;
    robot_rows(&robot, rows)?;
    print_cycle_parts(&robot);
    baseline_rows(&loop_cfg, &robot, rows)?;
    eprintln!("bench: 1/5 the loop, robot-paced, its core not warmed before the cycles");
    let cold = run_loop(&LoopBenchConfig {
        pacing: Pacing::Robot,
        cyclictest: false,
        warm_up_us: 0,
        ..loop_cfg.clone()
    })?;
    rows.push(Row {
        what: format!(
            "loop core step p99, warmed {} µs before the state is due vs not warmed",
            loop_cfg.warm_up_us
        ),
        ours: us(robot.cycles.core_step.p99_us),
        other: us(cold.cycles.core_step.p99_us),
        ratio: robot.cycles.core_step.p99_us / cold.cycles.core_step.p99_us,
        target: "",
    });

    eprintln!("bench: 2/5 the loop, timer-paced, and the ur_rtde-style loop");
    let timer = run_loop(&LoopBenchConfig {
        pacing: Pacing::Timer,
        cyclictest: false,
        ..loop_cfg.clone()
    })?;
    let peer = bench::timer_peer::run(&loop_cfg)?;
    rows.push(Row {
        what: "timer-paced wake-up p99, vs a loop paced like ur_rtde's waitPeriod".into(),
        ours: us(timer.cycles.wake.p99_us),
        other: us(peer.lateness.p99_us),
        ratio: timer.cycles.wake.p99_us / peer.lateness.p99_us,
        target: "",
    });
    rows.push(Row {
        what: "CPU of the loop's thread, timer-paced, vs the ur_rtde-style loop".into(),
        ours: format!("{:.1} %", 100.0 * timer.cpu_share),
        other: format!("{:.1} %", 100.0 * peer.cpu_share),
        ratio: timer.cpu_share / peer.cpu_share,
        target: "",
    });

    Ok(())
}

/// The robot-paced run against its baselines measured next: its command's send against a
/// bare `send(2)`, its wake-up and CPU against the same loop asleep throughout.
fn baseline_rows(
    loop_cfg: &LoopBenchConfig,
    robot: &LoopFigures,
    rows: &mut Vec<Row>,
) -> anyhow::Result<()> {
    eprintln!(
        "bench: 1/5 a bare send(2) of the command's bytes over loopback TCP, the same set-up"
    );
    let bare = bench::bare_send::run(loop_cfg)?;
    eprintln!("{TABLE_HEADER}\n{}", bare.row("bare send(2), 68 bytes"));
    rows.push(Row {
        what: format!(
            "loop command out p99, vs a bare send(2) of its {} bytes over loopback TCP once a period",
            bench::bare_send::SEND_BYTES
        ),
        ours: us(robot.cycles.io.send.p99_us),
        other: us(bare.p99_us),
        ratio: robot.cycles.io.send.p99_us / bare.p99_us,
        target: "",
    });
    eprintln!("bench: 1/5 the loop, robot-paced, asleep until the state comes (no polling window)");
    let asleep = run_loop(&LoopBenchConfig {
        pacing: Pacing::Robot,
        spin_us: 0,
        ..loop_cfg.clone()
    })?;
    rows.push(wake_row(
        "loop wake-up p99, robot-paced asleep throughout (no polling window), vs cyclictest beside it",
        &asleep,
        "",
    )?);
    rows.push(Row {
        what: format!(
            "CPU of the loop's thread, robot-paced, polling {} µs before the state vs asleep",
            loop_cfg.spin_us
        ),
        ours: format!("{:.1} %", 100.0 * robot.cpu_share),
        other: format!("{:.1} %", 100.0 * asleep.cpu_share),
        ratio: robot.cpu_share / asleep.cpu_share,
        target: "",
    });
    Ok(())
}

/// A run's wake-up p99 against cyclictest's beside it; an error when cyclictest did not run.
fn wake_row(what: &str, run: &LoopFigures, target: &'static str) -> anyhow::Result<Row> {
    let ct = run
        .cyclictest
        .as_ref()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(Row {
        what: what.into(),
        ours: us(run.cycles.wake.p99_us),
        other: us(ct.p99_us),
        ratio: run.cycles.wake.p99_us / ct.p99_us,
        target,
    })
}

/// The robot-paced run's rows: wake-up against cyclictest, the cycle and its core against
/// their targets, the command's send against the cycle's target.
fn robot_rows(robot: &LoopFigures, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    rows.push(wake_row(
        "loop wake-up p99, robot-paced, vs cyclictest beside it",
        robot,
        "≤ 1.1",
    )?);
    for (what, p99_us, target_us) in [
        (
            "loop whole cycle (core and IO) p99",
            robot.cycles.cycle.p99_us,
            30.0,
        ),
        ("loop core step p99", robot.cycles.core_step.p99_us, 10.0),
    ] {
        rows.push(Row {
            what: format!("{what}, vs the target"),
            ours: us(p99_us),
            other: us(target_us),
            ratio: p99_us / target_us,
            target: "< 1",
        });
    }
    rows.push(Row {
        what: "loop command out alone (RTDE encode, send over loopback) p99, vs the whole cycle's target".into(),
        ours: us(robot.cycles.io.send.p99_us),
        other: us(30.0),
        ratio: robot.cycles.io.send.p99_us / 30.0,
        target: "",
    });
    Ok(())
}

/// The simulator's command timing and the robot-paced cycle part by part, on stderr.
fn print_cycle_parts(robot: &LoopFigures) {
    if let Some(t) = &robot.timing {
        eprintln!("bench: simulator, robot pacing: {}", t.line());
    }
    eprintln!("bench: the robot-paced cycle part by part:\n{TABLE_HEADER}");
    eprintln!("{}", robot.cycles.core_step.row("core step"));
    for row in robot.cycles.part_rows("") {
        eprintln!("{row}");
    }
    eprintln!(
        "bench: nudge socket and chunk port read in the polling window in {:.1} % of the cycles",
        100.0 * robot.cycles.inputs_early
    );
}

/// iceoryx2 against a Unix socket pair.
fn delivery_rows(a: &Args, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    eprintln!("bench: 3/5 chunk delivery");
    let p50 = |mut v: Vec<u32>| {
        v.sort_unstable();
        f64::from(shm_types::stats::nearest_rank(&v, 0.5).unwrap_or(0))
    };
    let ice = p50(bench::delivery::iceoryx2_one_way_ns(a.round_trips)?);
    let unix = p50(bench::delivery::unix_one_way_ns(a.round_trips)?);
    rows.push(Row {
        what: "ActionChunk one-way delivery p50, iceoryx2 vs a Unix socket pair".into(),
        ours: us(ice / 1e3),
        other: us(unix / 1e3),
        ratio: ice / unix,
        target: "< 1",
    });

    Ok(())
}

/// Chunk inference against its FLOP bound.
fn chunk_rows(a: &Args, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    eprintln!("bench: 4/5 chunk inference");
    policy::runtime::init()?;
    let chunk = bench::graphs::chunk_vs_bound(&a.policy, a.chunks)?;
    rows.push(Row {
        what: format!(
            "chunk inference p50 ({}, 1 thread), vs its FLOP bound at {:.1} GFLOP/s",
            a.policy.display(),
            chunk.peak_flops / 1e9
        ),
        ours: us(chunk.p50_us),
        other: us(chunk.bound_us()),
        ratio: chunk.p50_us / chunk.bound_us(),
        target: "≤ 3",
    });
    rows.push(Row {
        what: "the same vs the FLOPs left with the condition's part once a chunk and the time part kept".into(),
        ours: us(chunk.p50_us),
        other: us(chunk.split_bound_us()),
        ratio: chunk.p50_us / chunk.split_bound_us(),
        target: "",
    });
    rows.push(Row {
        what: "the same vs the graphs as packaged (whole trunk every step, unfused), alternating chunk by chunk".into(),
        ours: us(chunk.p50_us),
        other: us(chunk.whole_p50_us),
        ratio: chunk.p50_us / chunk.whole_p50_us,
        target: "< 1",
    });
    Ok(())
}

/// FlowCorrect's training against retraining's.
fn training_rows(a: &Args, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    eprintln!("bench: 5/5 FlowCorrect against retraining");
    let scratch = tempfile::Builder::new().prefix("bench-fc-rt-").tempdir()?;
    let (data, base) = generate(
        &GenerateOptions {
            cases: 4,
            corrections: 10,
            anchors: 5,
            config: None,
        },
        scratch.path(),
    )?;
    let opts = MethodOptions {
        rt_epochs: a.rt_epochs,
        threads: a.threads,
        ..MethodOptions::default()
    };
    let fc = run_method(&data, &base, &opts, Method::Fc)?;
    let rt = run_method(&data, &base, &opts, Method::Rt)?;
    rows.push(Row {
        what: format!(
            "FlowCorrect training ({} + {} epochs) vs retraining ({} epochs), same data",
            opts.fc_epochs, opts.gate_epochs, opts.rt_epochs
        ),
        ours: format!("{:.2} s", fc.wall_s),
        other: format!("{:.2} s", rt.wall_s),
        ratio: fc.wall_s / rt.wall_s,
        target: "< 0.1",
    });

    Ok(())
}

/// Microseconds, with the precision the size asks for.
fn us(x: f64) -> String {
    if x < 10.0 {
        format!("{x:.2} µs")
    } else {
        format!("{x:.1} µs")
    }
}

/// The table, Markdown.
fn print_table(rows: &[Row]) {
    println!("| measured in this run | ours | beside it | ratio | target |");
    println!("|---|---|---|---|---|");
    for r in rows {
        println!(
            "| {} | {} | {} | {:.2} | {} |",
            r.what, r.ours, r.other, r.ratio, r.target
        );
    }
}
