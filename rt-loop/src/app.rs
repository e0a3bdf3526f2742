//! The rt-loop process: command line, configuration, set-up of every edge before the first
//! cycle, the loop, and the safe shutdown (ctrlc and SIGTERM stop the servo, flush the
//! recorder and exit 0).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::ScopedJoinHandle;

use heapless::spsc::Consumer;

use shm_types::clock::monotonic_now_ns;
use shm_types::episode::{EpisodeKind, EpisodeMeta, Outcome};

use crate::config::{LoopConfig, NudgeInputConfig, RecorderConfig, ServicesConfig};
use crate::control_loop::ControlLoop;
use crate::nudge_input::NudgeInput;
use crate::ports::LoopPorts;
use crate::recorder::{
    RecordItem, RecordSink, RecorderControl, RecorderReport, new_queue, run_recorder,
};
use crate::robot_link::RobotLink;
use crate::rt_setup::{Pacing, RtConfig};
use crate::rtde_link::RtdeLink;
pub use crate::run_summary::{RunSummary, print_summary};
use rtde::{RtdeClient, RtdeConfig};

/// rt-loop's command line.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "rt-loop",
    version,
    about = "The 125 Hz FlowCorrect control loop"
)]
pub struct Cli {
    /// Configuration file (TOML); defaults apply without one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override `robot.host` (the UR controller or `ur-sim`).
    #[arg(long, visible_alias = "robot")]
    pub robot_host: Option<String>,
    /// Override `robot.rtde_port`.
    #[arg(long)]
    pub rtde_port: Option<u16>,
    /// Override `robot.script_port`.
    #[arg(long)]
    pub script_port: Option<u16>,
    /// Override `nudge_input.listen`.
    #[arg(long)]
    pub nudge_listen: Option<SocketAddr>,
    /// Override `services.prefix`.
    #[arg(long, visible_alias = "prefix")]
    pub service_prefix: Option<String>,
    /// Override `rt.priority` (0 = normal scheduling).
    #[arg(long)]
    pub priority: Option<i32>,
    /// Override `rt.cpu`.
    #[arg(long)]
    pub cpu: Option<i32>,
    /// Override `rt.pacing`: `timer` (the loop's own 8 ms deadline) or `robot` (each cycle
    /// starts when the controller's state package arrives).
    #[arg(long, value_enum)]
    pub pacing: Option<Pacing>,
    /// Override `rt.warm_up_us`: how long before a cycle is due the core is warmed, µs
    /// (0: never).
    #[arg(long)]
    pub warm_up_us: Option<u32>,
    /// Override `rt.spin_us`: robot pacing, how long before the state is due the loop polls
    /// for it instead of sleeping, µs (0: never).
    #[arg(long)]
    pub spin_us: Option<u32>,
    /// Do not lock memory.
    #[arg(long)]
    pub no_mlock: bool,
    /// Override `recorder.directory`.
    #[arg(long)]
    pub record_dir: Option<PathBuf>,
    /// Override `recorder.task`.
    #[arg(long)]
    pub task: Option<String>,
    /// Episode number carried in chunk requests.
    #[arg(long, default_value_t = 1)]
    pub episode: u64,
    /// Fault drill: panic inside the loop body after this many cycles (about 8 ms each), to
    /// check on the real stack that a bug in the loop stops the servo and keeps the recording
    /// (the process then exits with Rust's panic code, 101).
    #[arg(long, value_name = "CYCLES")]
    pub drill_panic_after_cycles: Option<u64>,
}

impl Cli {
    /// The configuration: the file (or defaults) with the flags applied, validated.
    pub fn config(&self) -> anyhow::Result<LoopConfig> {
        let mut c = match &self.config {
            Some(path) => LoopConfig::load(path)?,
            None => LoopConfig::default(),
        };
        if let Some(v) = &self.robot_host {
            c.robot.host = v.clone();
        }
        if let Some(v) = self.rtde_port {
            c.robot.rtde_port = v;
        }
        if let Some(v) = self.script_port {
            c.robot.script_port = v;
        }
        if let Some(v) = self.nudge_listen {
            c.nudge_input.listen = v;
        }
        if let Some(v) = &self.service_prefix {
            c.services.prefix = v.clone();
        }
        if let Some(v) = self.priority {
            c.rt.priority = v;
        }
        if let Some(v) = self.cpu {
            c.rt.cpu = v;
        }
        if let Some(v) = self.pacing {
            c.rt.pacing = v;
        }
        if let Some(v) = self.warm_up_us {
            c.rt.warm_up_us = v;
        }
        if let Some(v) = self.spin_us {
            c.rt.spin_us = v;
        }
        if self.no_mlock {
            c.rt.lock_memory = false;
        }
        if let Some(v) = &self.record_dir {
            c.recorder.directory = v.clone();
        }
        if let Some(v) = &self.task {
            c.recorder.task = v.clone();
        }
        c.validate()?;
        Ok(c)
    }
}

/// The line rt-loop prints on stdout once every edge is set up and the loop runs.
pub const READY_LINE: &str = "rt-loop: ready";

/// Exit code when set-up failed (configuration, robot connection, ports, nudge socket).
pub const EXIT_SETUP_FAILED: i32 = 2;

/// What one run of the loop is: the episode and the fault drill, if any.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// Episode number carried in chunk requests and the recording's name.
    pub episode: u64,
    /// Panic inside the loop body after this many cycles ([`Cli::drill_panic_after_cycles`]).
    pub drill_panic_after_cycles: Option<u64>,
}

/// Finishes the recording (as aborted) when dropped, also while a panic unwinds.
struct FinishOnDrop<'a>(&'a RecorderControl);

impl Drop for FinishOnDrop<'_> {
    fn drop(&mut self) {
        self.0.finish(Outcome::Aborted);
    }
}

/// Runs the loop with `config` on the link `connect` opens, until it stops; `stop` (raised by
/// ctrlc / SIGTERM) asks for a safe stop. The slow set-up (iceoryx2 services, the nudge
/// socket) comes first and `connect` last: once the servo program runs, its watchdog stops it
/// unless the loop writes within a few cycles.
pub fn run_with_link<L: RobotLink>(
    config: &LoopConfig,
    connect: impl FnOnce() -> anyhow::Result<L>,
    run: RunOptions,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<RunSummary> {
    let episode = run.episode;
    let ports = open_ports(&config.services)?;
    let nudge = open_nudge_input(&config.nudge_input)?;
    let link = connect()?;
    let mut queue = new_queue();
    let (producer, consumer) = queue.split();
    let recording = !config.recorder.directory.as_os_str().is_empty();
    let control = RecorderControl::new();
    std::thread::scope(|scope| {
        let recorder =
            recording.then(|| spawn_recorder(scope, &config.recorder, episode, consumer, &control));
        let sink = recording.then(|| RecordSink::new(producer));
        // The recorder finishes its episode however the loop ends, a panic included: the
        // scope waits for the recorder thread, which waits for `finish`.
        let finish = FinishOnDrop(&control);
        let result = run_loop(config, link, ports, nudge, sink, run, &stop);
        drop(finish);
        let mut summary = result?;
        if let Some(handle) = recorder {
            summary.episode = join_recorder(handle)?;
        }
        Ok(summary)
    })
}

/// Opens the loop's iceoryx2 services under the configured prefix.
fn open_ports(services: &ServicesConfig) -> anyhow::Result<LoopPorts> {
    let ports = LoopPorts::open(&services.prefix)?;
    eprintln!(
        "rt-loop: iceoryx2 services under {:?}",
        shm_types::services::scoped(&services.prefix, "flowcorrect")
    );
    Ok(ports)
}

/// Binds the nudge socket (taking only the configured device's datagrams, if one is set) and
/// warns when any host that reaches it could steer the arm.
fn open_nudge_input(cfg: &NudgeInputConfig) -> anyhow::Result<NudgeInput> {
    let key = cfg
        .key_file
        .as_deref()
        .map(crate::nudge_auth::NudgeKey::from_file)
        .transpose()?;
    let nudge = NudgeInput::bind(cfg.listen)
        .map_err(|e| anyhow::anyhow!("nudge input {}: {e}", cfg.listen))?
        .only_from(cfg.device)
        .with_key(key);
    if let Some(f) = &cfg.key_file {
        eprintln!(
            "rt-loop: nudge packets must be signed with the key in {}",
            f.display()
        );
    }
    match cfg.device {
        Some(d) => eprintln!(
            "rt-loop: nudge packets on udp {}, only from {d}",
            nudge.local_addr()?
        ),
        None => eprintln!("rt-loop: nudge packets on udp {}", nudge.local_addr()?),
    }
    if cfg.device.is_none() && cfg.key_file.is_none() && !cfg.listen.ip().is_loopback() {
        eprintln!(
            "rt-loop: WARNING: nudge input listens on {} with no device address \
             ([nudge_input] device) and no key ([nudge_input] key_file): any host that \
             reaches it can steer the arm",
            cfg.listen
        );
    }
    Ok(nudge)
}

/// The meta of the episode `episode` records (a rollout of the configured task).
fn episode_meta(recorder: &RecorderConfig, episode: u64) -> EpisodeMeta {
    EpisodeMeta {
        task: recorder.task.clone(),
        seed: recorder.seed,
        kind: EpisodeKind::Rollout,
        outcome: None,
        policy_id: 0,
        adapter_id: 0,
        config_hash: String::new(),
        labels: vec![format!("episode-{episode}")],
    }
}

/// Starts the recorder thread on `consumer`, writing a new rollout file in the configured
/// directory (created if missing) until `control` says finish.
fn spawn_recorder<'scope, 'q: 'scope>(
    scope: &'scope std::thread::Scope<'scope, '_>,
    recorder: &RecorderConfig,
    episode: u64,
    consumer: Consumer<'q, RecordItem>,
    control: &RecorderControl,
) -> ScopedJoinHandle<'scope, RecorderReport> {
    let dir = recorder.directory.clone();
    let meta = episode_meta(recorder, episode);
    let control = control.clone();
    std::fs::create_dir_all(&dir).ok();
    let path = dir.join(format!(
        "rollout-{}-{}.{}",
        episode,
        monotonic_now_ns(),
        shm_types::episode::EXTENSION
    ));
    std::thread::Builder::new()
        .name("recorder".into())
        .spawn_scoped(scope, move || run_recorder(consumer, path, meta, control))
        .expect("spawn recorder thread")
}

/// Builds the loop on `link` (waiting for the first robot state), applies the real-time
/// set-up, announces readiness and runs until the loop stops; then finishes the link.
fn run_loop<L: RobotLink>(
    config: &LoopConfig,
    link: L,
    ports: LoopPorts,
    nudge: NudgeInput,
    sink: Option<RecordSink<'_>>,
    run: RunOptions,
    stop: &AtomicBool,
) -> anyhow::Result<RunSummary> {
    let mut lp = ControlLoop::new(
        config.core(),
        link,
        Some(ports),
        Some(nudge),
        sink,
        run.episode,
        5_000_000_000,
    )
    .map_err(|e| anyhow::anyhow!("no robot state: {e}"))?;
    lp.set_panic_after_cycles(run.drill_panic_after_cycles);
    if let Some(n) = run.drill_panic_after_cycles {
        eprintln!("rt-loop: fault drill: the loop body panics after {n} cycles");
    }
    apply_rt_setup(&config.rt);
    let pacing = lp.set_pacing(config.rt.pacing);
    lp.set_warm_up(config.rt.warm_up_us);
    lp.set_spin(config.rt.spin_us);
    eprintln!(
        "rt-loop: running at 125 Hz, {}",
        match pacing {
            Pacing::Timer => "paced by its own timer",
            Pacing::Robot => "paced by the robot's state packages",
        }
    );
    print_ready_line();
    let reason = lp.run(stop);
    lp.link_mut().finish();
    Ok(RunSummary {
        reason,
        cycles: lp.counters.cycles,
        deadline_misses: lp.counters.deadline_misses,
        pacing,
        state_timeouts: lp.counters.state_timeouts,
        warm_ups: lp.counters.warm_ups,
        envelope_clamps: lp.core().envelope().clamps,
        command: *lp.core().stats(),
        pace_fraction: config.schedule.pace_fraction,
        paced_cycles: lp.core().schedule().paced,
        chunk_lag_ns: lp.core().schedule().lag_ns(),
        wake_p99_ns: lp.wake_histogram.quantile_ns(0.99),
        core_step_p99_ns: lp.core_step_histogram.quantile_ns(0.99),
        cycle_p99_ns: lp.compute_histogram.quantile_ns(0.99),
        recorder_drops: lp.recorder_drops(),
        nudge_drops: lp.intake().dropped() + lp.nudge_foreign(),
        episode: None,
    })
}

/// Applies the real-time set-up to the calling (loop) thread and prints its report, warning
/// when any step was refused.
fn apply_rt_setup(rt: &RtConfig) {
    let report = crate::rt_setup::apply(rt);
    for line in report.lines() {
        eprintln!("{line}");
    }
    if report.degraded() {
        eprintln!("rt-loop: WARNING: running without full real-time set-up (see above)");
    }
}

/// Prints [`READY_LINE`], the one line a parent process waits for (stdout, flushed).
fn print_ready_line() {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{READY_LINE}").ok();
    out.flush().ok();
}

/// Waits for the recorder thread and prints what it wrote; returns the episode file, if one
/// was written.
fn join_recorder(handle: ScopedJoinHandle<'_, RecorderReport>) -> anyhow::Result<Option<PathBuf>> {
    let report = handle
        .join()
        .map_err(|_| anyhow::anyhow!("recorder thread panicked"))?;
    if let Some(e) = report.error {
        eprintln!("rt-loop: recorder error: {e}");
    }
    eprintln!(
        "rt-loop: recorded {} steps, {} chunks",
        report.steps, report.chunks
    );
    Ok(report.path)
}

/// The RTDE connection settings of a configuration.
pub fn rtde_config(config: &LoopConfig) -> RtdeConfig {
    RtdeConfig {
        host: config.robot.host.clone(),
        rtde_port: config.robot.rtde_port,
        script_port: config.robot.script_port,
        ..RtdeConfig::default()
    }
}

/// The whole process after the command line is parsed: open the services and the nudge socket,
/// connect to the controller (upload the servo program, handshake), run the loop until it stops
/// or `stop` is raised, stop the servo program. Errors are set-up failures.
pub fn run_robot(cli: &Cli, stop: Arc<AtomicBool>) -> anyhow::Result<RunSummary> {
    let config = cli.config()?;
    let rtde = rtde_config(&config);
    let connect = || {
        eprintln!(
            "rt-loop: connecting to {}:{} (script port {})",
            rtde.host, rtde.rtde_port, rtde.script_port
        );
        let client = RtdeClient::connect(&rtde).map_err(|e| {
            anyhow::anyhow!(
                "robot {}:{}: {e}",
                config.robot.host,
                config.robot.rtde_port
            )
        })?;
        let v = client.controller_version();
        eprintln!(
            "rt-loop: controller {}.{}.{}.{}, servo program running",
            v.major, v.minor, v.bugfix, v.build
        );
        RtdeLink::new(client).map_err(|e| anyhow::anyhow!("robot state: {e}"))
    };
    let run = RunOptions {
        episode: cli.episode,
        drill_panic_after_cycles: cli.drill_panic_after_cycles,
    };
    run_with_link(&config, connect, run, stop)
}

/// Installs the ctrlc / SIGTERM handler that raises the returned flag.
pub fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))?;
    Ok(stop)
}
