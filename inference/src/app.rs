//! The inference process: command-line settings and the serving loop over the iceoryx2 ports.

use crate::ipc::Ports;
use crate::loader::{AdapterTrust, LoadJob, Loader, LoaderConfig, LoaderEvent};
use crate::recorder::Recorder;
use crate::server::{AdapterGuard, Server};
use policy::adapter_check::{DEFAULT_MAX_PROBE_VELOCITY, load_adapter};
use policy::package::PolicyPackage;
use policy::runner::PolicyRunner;
use policy::signing::AdapterVerifier;
use shm_types::clock::MonotonicClock;
use shm_types::clock::monotonic_now_ns;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::inference_to_tools::{InferenceStatus, ServingState};
use shm_types::trainer_to_inference::{AdapterAction, AdapterCommand};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Settings of the inference process.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "inference",
    about = "Runs a policy package (and an adapter) in ONNX Runtime and serves action chunks over iceoryx2."
)]
pub struct Args {
    /// Policy package folder.
    #[arg(long)]
    pub policy: PathBuf,
    /// Adapter package folder to start with.
    #[arg(long)]
    pub adapter: Option<PathBuf>,
    /// Folder watched for new adapter packages (each a subfolder with adapter.toml).
    #[arg(long)]
    pub watch: Option<PathBuf>,
    /// Folder the per-chunk records (episode files) are written to.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Service-name prefix (several stacks on one machine).
    #[arg(long, default_value = "")]
    pub service_prefix: String,
    /// Intra-op threads per ONNX Runtime session.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Euler steps N (default: the package's).
    #[arg(long)]
    pub ode_steps: Option<usize>,
    /// Seed of the x0 noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seconds between status lines (0: only at exit; at most a day).
    #[arg(long, default_value_t = 5.0, value_parser = status_period)]
    pub status_every_s: f64,
    /// Bound on |velocity| in an adapter's probe run.
    #[arg(long, default_value_t = DEFAULT_MAX_PROBE_VELOCITY)]
    pub max_probe_velocity: f32,
    /// Load adapters only from inside this folder (announced paths elsewhere are refused).
    #[arg(long)]
    pub adapter_dir: Option<PathBuf>,
    /// Load adapters only when signed by the trainer key whose public half is in this file
    /// (64 hexadecimal digits; `trainer correct --signing-key`).
    #[arg(long)]
    pub adapter_public_key: Option<PathBuf>,
    /// Run-time guard on adapted chunks: an adapter whose chunk puts the row due now further
    /// than this from the measured TCP position (or two rows 0.1 s apart further apart than
    /// this), or whose run fails, is rolled back before the chunk is sent; the request is
    /// answered by the adapter before it (at last the base policy). Off when not given.
    #[arg(long, value_name = "METRES", value_parser = guard_distance)]
    pub guard_distance_m: Option<f32>,
    /// Seam guidance.
    #[command(flatten)]
    pub seam: crate::seam::SeamArgs,
}

/// `--guard-distance-m`: a finite distance in (0, 2] m.
fn guard_distance(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if v.is_finite() && v > 0.0 && v <= 2.0 {
        Ok(v)
    } else {
        Err(format!("{s}: the guard's distance must be in (0, 2] m"))
    }
}

/// `--status-every-s`: a finite number of seconds in [0, 86 400].
fn status_period(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if v.is_finite() && (0.0..=86_400.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{s}: seconds between status lines must be in [0, 86400]"
        ))
    }
}

fn adapter_label(server: &Server) -> String {
    match server.runner().adapter() {
        Some(a) => format!("{:016x} v{}", a.id, a.version),
        None => "none".into(),
    }
}

/// Seconds between two status samples on `inference_status`.
const STATUS_SAMPLE_PERIOD: Duration = Duration::from_secs(1);

/// The serving statistics as the `inference_status` payload.
fn status_sample(
    server: &mut Server,
    seq: u64,
    state: ServingState,
    inputs_dropped: u64,
) -> InferenceStatus {
    let s = server.stats_mut().summary();
    let (adapter_id, adapter_version) = server
        .runner()
        .adapter()
        .map_or((0, 0), |a| (a.id, a.version));
    InferenceStatus {
        header: Header::new(seq, monotonic_now_ns()),
        chunks: s.served,
        failed: s.failed,
        adapter_id,
        inputs_dropped,
        records_dropped: server.records_dropped(),
        gate_open_rate: s.gate_open_rate,
        p50_us: s.p50_us,
        p99_us: s.p99_us,
        max_us: s.max_us,
        adapter_version,
        state: state as u32,
        reserved: 0,
    }
}

/// The status as a log line, for people reading inference's output.
fn status_line(s: &InferenceStatus) -> String {
    let adapter = match s.adapter() {
        Some(v) => format!("{:016x} v{v}", s.adapter_id),
        None => "none".into(),
    };
    format!(
        "inference: status chunks={} failed={} p50={}us p99={}us max={}us adapter={} gate_open_rate={:.3} records_dropped={} inputs_dropped={}",
        s.chunks,
        s.failed,
        s.p50_us,
        s.p99_us,
        s.max_us,
        adapter,
        s.gate_open_rate,
        s.records_dropped,
        s.inputs_dropped
    )
}

fn drain_inputs(ports: &Ports, server: &mut Server, dropped: &mut u64) {
    while let Ok(Some(s)) = ports.robot_state.receive() {
        if s.header.is_current() {
            server.history_mut().push_state(&s);
        } else {
            *dropped += 1;
        }
    }
    while let Ok(Some(c)) = ports.point_cloud.receive() {
        if c.header.is_current() {
            server.history_mut().push_cloud(&c);
        } else {
            *dropped += 1;
        }
    }
}

/// The serving state between two loop turns.
struct Serving {
    server: Server,
    loader: Loader,
    ports: Ports,
    chunk: ActionChunk,
    inputs_dropped: u64,
    status_seq: u64,
}

/// Loads the policy (and the starting adapter), starts the loader and opens the ports.
fn start(args: &Args) -> anyhow::Result<Serving> {
    let policy = PolicyPackage::load(&args.policy)?;
    let mut runner = PolicyRunner::new(&policy, args.threads)?;
    if let Some(n) = args.ode_steps {
        runner.set_ode_steps(n)?;
    }
    let trust = AdapterTrust {
        folder: args.adapter_dir.clone(),
        verifier: args
            .adapter_public_key
            .as_deref()
            .map(AdapterVerifier::from_file)
            .transpose()?,
    };
    let loader_cfg = LoaderConfig {
        threads: args.threads,
        max_probe_velocity: args.max_probe_velocity,
        watch: args.watch.clone(),
        trust: trust.clone(),
    };
    if let Some(dir) = &args.adapter {
        trust.check(dir)?;
        let mut probe = PolicyRunner::new(&policy, args.threads)?;
        let a = load_adapter(
            dir,
            &policy,
            &mut probe,
            args.threads,
            args.max_probe_velocity,
        )?;
        eprintln!(
            "inference: adapter {:016x} v{} from {}",
            a.id,
            a.version,
            dir.display()
        );
        runner.swap_adapter(Some(a));
    }
    let policy_id = runner.policy_id();
    let mut server = Server::new(runner, args.seed);
    server.set_guard(args.guard_distance_m.map(AdapterGuard::new));
    let seam = args.seam.config();
    server.set_seam(seam);
    if let Some(dir) = &args.record {
        server.set_recorder(Recorder::start(dir)?);
    }
    let loader = Loader::start(policy, loader_cfg)?;
    server.set_retire(loader.retire_sender());
    let ports = Ports::open(&args.service_prefix)?;
    eprintln!(
        "inference: policy {policy_id:016x} from {}",
        args.policy.display()
    );
    if seam.enabled {
        eprintln!(
            "inference: seam guidance on: rows due before a chunk's start pinned to the chunk \
             before it, {} more with falling weights",
            seam.decay_rows
        );
    }
    Ok(Serving {
        server,
        loader,
        ports,
        chunk: ActionChunk::default(),
        inputs_dropped: 0,
        status_seq: 0,
    })
}

impl Serving {
    /// Publishes a status sample and returns it.
    fn publish_status(&mut self, state: ServingState) -> InferenceStatus {
        self.status_seq += 1;
        let s = status_sample(
            &mut self.server,
            self.status_seq,
            state,
            self.inputs_dropped,
        );
        self.ports.publish_status(&s);
        s
    }

    /// Acts on every adapter command received.
    fn adapter_commands(&mut self) {
        while let Ok(Some(cmd)) = self.ports.adapter.receive() {
            if !cmd.header.is_current() {
                eprintln!(
                    "inference: adapter command dropped: layout version {} (this build reads {})",
                    cmd.header.layout_version,
                    shm_types::header::LAYOUT_VERSION
                );
                self.inputs_dropped += 1;
                continue;
            }
            self.adapter_command(&cmd);
        }
    }

    fn adapter_command(&mut self, cmd: &AdapterCommand) {
        match AdapterAction::from_u32(cmd.action) {
            // An announcement must name the hash of the manifest it means: without one,
            // anything at that path would be loaded.
            Some(AdapterAction::Load) if cmd.sha256.iter().all(|b| *b == 0) => {
                eprintln!(
                    "inference: adapter command rejected: {} announced without a sha256",
                    cmd.path_str().unwrap_or("<not UTF-8>")
                );
                self.inputs_dropped += 1;
            }
            Some(AdapterAction::Load) => match cmd.path_str() {
                Some(p) => self.loader.request(LoadJob {
                    path: PathBuf::from(p),
                    sha256: Some(hex::encode(cmd.sha256)),
                }),
                None => eprintln!("inference: adapter command rejected: path is not valid UTF-8"),
            },
            Some(AdapterAction::Rollback) => {
                let changed = self.server.rollback();
                eprintln!(
                    "inference: rollback {}; adapter now {}",
                    if changed {
                        "done"
                    } else {
                        "ignored (nothing to roll back to)"
                    },
                    adapter_label(&self.server)
                );
            }
            Some(AdapterAction::Unload) => {
                self.server.unload();
                eprintln!("inference: adapter unloaded; running the base policy");
            }
            None => eprintln!(
                "inference: adapter command rejected: unknown action {}",
                cmd.action
            ),
        }
    }

    /// Installs the adapters the loader validated and reports the ones it refused.
    fn loader_events(&mut self) {
        while let Some(ev) = self.loader.poll() {
            match ev {
                LoaderEvent::Ready {
                    adapter,
                    path,
                    took,
                } => {
                    let label = format!("{:016x} v{}", adapter.id, adapter.version);
                    self.server.install(*adapter);
                    eprintln!(
                        "inference: adapter {label} installed from {} (validated in {} ms)",
                        path.display(),
                        took.as_millis()
                    );
                }
                LoaderEvent::Rejected { path, reason } => {
                    eprintln!(
                        "inference: adapter rejected: {} ({reason}); still serving adapter {}",
                        path.display(),
                        adapter_label(&self.server)
                    );
                }
            }
        }
    }

    /// Answers every chunk request received.
    fn requests(&mut self, clock: &MonotonicClock) {
        drain_inputs(&self.ports, &mut self.server, &mut self.inputs_dropped);
        while let Ok(Some(req)) = self.ports.chunk_request.receive() {
            if !req.header.is_current() {
                self.inputs_dropped += 1;
                continue;
            }
            // Everything published before the request is in the history when it is answered.
            drain_inputs(&self.ports, &mut self.server, &mut self.inputs_dropped);
            match self.server.handle_request(&req, clock, &mut self.chunk) {
                Ok(()) => {
                    if let Err(e) = self.ports.publish(&self.chunk) {
                        eprintln!("inference: chunk {} not sent: {e}", req.request_seq);
                    }
                }
                Err(e) => eprintln!("inference: request {} got no chunk: {e}", req.request_seq),
            }
            if let Some(r) = self.server.take_refused() {
                eprintln!(
                    "inference: adapter {:016x} v{} rolled back at run time: {}; now serving {}",
                    r.adapter_id,
                    r.adapter_version,
                    r.why,
                    adapter_label(&self.server)
                );
            }
        }
    }
}

/// Runs the process until `stop` is set. Once every port is open it publishes its first
/// `inference_status` sample (its readiness, [`ServingState::Serving`]) and prints
/// `inference: ready`; then a sample every second, a status line every
/// `--status-every-s`, and a last sample ([`ServingState::Stopped`]) and line at exit.
pub fn run(args: &Args, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let mut serving = start(args)?;
    serving.publish_status(ServingState::Serving);
    println!("inference: ready");
    let clock = MonotonicClock;
    let status_every = (args.status_every_s > 0.0)
        .then(|| Duration::try_from_secs_f64(args.status_every_s).ok())
        .flatten();
    let (mut last_line, mut last_sample) = (Instant::now(), Instant::now());
    while !stop.load(Ordering::Relaxed) {
        serving.ports.wait();
        serving.adapter_commands();
        serving.loader_events();
        serving.requests(&clock);
        let line_due = status_every.is_some_and(|p| last_line.elapsed() >= p);
        if line_due || last_sample.elapsed() >= STATUS_SAMPLE_PERIOD {
            last_sample = Instant::now();
            let s = serving.publish_status(ServingState::Serving);
            if line_due {
                last_line = last_sample;
                eprintln!("{}", status_line(&s));
            }
        }
    }
    let last = serving.publish_status(ServingState::Stopped);
    eprintln!("{}", status_line(&last));
    drop(serving);
    Ok(())
}
