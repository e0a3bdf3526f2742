//! The inference process: command-line settings and the serving loop over the iceoryx2 ports.

use crate::ipc::Ports;
use crate::loader::{LoadJob, Loader, LoaderConfig, LoaderEvent};
use crate::recorder::Recorder;
use crate::server::Server;
use policy::adapter_check::{DEFAULT_MAX_PROBE_VELOCITY, load_adapter};
use policy::package::PolicyPackage;
use policy::runner::PolicyRunner;
use shm_types::clock::MonotonicClock;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::trainer_to_inference::AdapterAction;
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
    pub prefix: String,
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

fn status_line(server: &mut Server) -> String {
    let s = server.stats_mut().summary();
    let adapter = adapter_label(server);
    format!(
        "inference: status chunks={} failed={} p50={}us p99={}us max={}us adapter={} gate_open_rate={:.3} records_dropped={}",
        s.served,
        s.failed,
        s.p50_us,
        s.p99_us,
        s.max_us,
        adapter,
        s.gate_open_rate,
        server.records_dropped()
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

/// Runs the process until `stop` is set. Prints `inference: ready` once every port is open.
pub fn run(args: &Args, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let policy = PolicyPackage::load(&args.policy)?;
    let mut runner = PolicyRunner::new(&policy, args.threads)?;
    if let Some(n) = args.ode_steps {
        runner.set_ode_steps(n)?;
    }
    let loader_cfg = LoaderConfig {
        threads: args.threads,
        max_probe_velocity: args.max_probe_velocity,
        watch: args.watch.clone(),
    };
    if let Some(dir) = &args.adapter {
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
    if let Some(dir) = &args.record {
        server.set_recorder(Recorder::start(dir)?);
    }
    let loader = Loader::start(policy, loader_cfg)?;
    server.set_retire(loader.retire_sender());
    let ports = Ports::open(&args.prefix)?;
    eprintln!(
        "inference: policy {policy_id:016x} from {}",
        args.policy.display()
    );
    println!("inference: ready");
    let clock = MonotonicClock;
    let mut chunk = ActionChunk::default();
    let status_every = (args.status_every_s > 0.0)
        .then(|| Duration::try_from_secs_f64(args.status_every_s).ok())
        .flatten();
    let mut last_status = Instant::now();
    let mut dropped_inputs = 0u64;
    while !stop.load(Ordering::Relaxed) {
        ports.wait();
        while let Ok(Some(cmd)) = ports.adapter.receive() {
            if !cmd.header.is_current() {
                eprintln!(
                    "inference: adapter command dropped: layout version {} (this build reads {})",
                    cmd.header.layout_version,
                    shm_types::header::LAYOUT_VERSION
                );
                dropped_inputs += 1;
                continue;
            }
            match AdapterAction::from_u32(cmd.action) {
                // An announcement must name the hash of the manifest it means: without one,
                // anything at that path would be loaded.
                Some(AdapterAction::Load) if cmd.sha256.iter().all(|b| *b == 0) => {
                    eprintln!(
                        "inference: adapter command rejected: {} announced without a sha256",
                        cmd.path_str().unwrap_or("<not UTF-8>")
                    );
                    dropped_inputs += 1;
                }
                Some(AdapterAction::Load) => match cmd.path_str() {
                    Some(p) => {
                        loader.request(LoadJob {
                            path: PathBuf::from(p),
                            sha256: Some(hex::encode(cmd.sha256)),
                        });
                    }
                    None => {
                        eprintln!("inference: adapter command rejected: path is not valid UTF-8")
                    }
                },
                Some(AdapterAction::Rollback) => {
                    let changed = server.rollback();
                    eprintln!(
                        "inference: rollback {}; adapter now {}",
                        if changed {
                            "done"
                        } else {
                            "ignored (nothing to roll back to)"
                        },
                        adapter_label(&server)
                    );
                }
                Some(AdapterAction::Unload) => {
                    server.unload();
                    eprintln!("inference: adapter unloaded; running the base policy");
                }
                None => eprintln!(
                    "inference: adapter command rejected: unknown action {}",
                    cmd.action
                ),
            }
        }
        while let Some(ev) = loader.poll() {
            match ev {
                LoaderEvent::Ready {
                    adapter,
                    path,
                    took,
                } => {
                    let label = format!("{:016x} v{}", adapter.id, adapter.version);
                    server.install(*adapter);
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
                        adapter_label(&server)
                    );
                }
            }
        }
        drain_inputs(&ports, &mut server, &mut dropped_inputs);
        while let Ok(Some(req)) = ports.chunk_request.receive() {
            if !req.header.is_current() {
                dropped_inputs += 1;
                continue;
            }
            // Everything published before the request is in the history when it is answered.
            drain_inputs(&ports, &mut server, &mut dropped_inputs);
            match server.handle_request(&req, &clock, &mut chunk) {
                Ok(()) => {
                    if let Err(e) = ports.publish(&chunk) {
                        eprintln!("inference: chunk {} not sent: {e}", req.request_seq);
                    }
                }
                Err(e) => eprintln!("inference: request {} got no chunk: {e}", req.request_seq),
            }
        }
        if status_every.is_some_and(|p| last_status.elapsed() >= p) {
            last_status = Instant::now();
            eprintln!(
                "{} inputs_dropped={dropped_inputs}",
                status_line(&mut server)
            );
        }
    }
    eprintln!(
        "{} inputs_dropped={dropped_inputs}",
        status_line(&mut server)
    );
    drop(ports);
    Ok(())
}
