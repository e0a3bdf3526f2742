//! The adapter loader thread: validates announced packages (and packages appearing in a watched
//! folder) on its own copy of the base policy, hands ready adapters to the serving thread, and
//! drops the adapters the serving thread retires. Serving never waits for it.

use policy::adapter_check::load_adapter;
use policy::package::{ADAPTER_MANIFEST, PolicyPackage};
use policy::runner::{Adapter, PolicyRunner};
use policy::signing::AdapterVerifier;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

/// How often the watched folder is scanned.
pub const WATCH_PERIOD: Duration = Duration::from_millis(100);

/// What the loader reports to the serving thread.
pub enum LoaderEvent {
    /// A package passed every check; install it between two chunks.
    Ready {
        /// The adapter (boxed: it is large and travels through a channel).
        adapter: Box<Adapter>,
        /// Its folder.
        path: PathBuf,
        /// Time spent validating.
        took: Duration,
    },
    /// A package failed a check; the current adapter keeps serving.
    Rejected {
        /// Its folder.
        path: PathBuf,
        /// The check that failed, with details.
        reason: String,
    },
}

/// A load request: the package folder and, when announced with one, the expected sha256 of its
/// manifest.
pub struct LoadJob {
    /// Package folder.
    pub path: PathBuf,
    /// Expected manifest sha256 (hex), if announced.
    pub sha256: Option<String>,
}

/// Settings of the loader.
#[derive(Clone, Debug)]
pub struct LoaderConfig {
    /// Intra-op threads of the adapter's sessions.
    pub threads: usize,
    /// Bound on |velocity| in the probe run.
    pub max_probe_velocity: f32,
    /// Folder to watch for new packages (its subfolders holding `adapter.toml`).
    pub watch: Option<PathBuf>,
    /// Who may supply adapters.
    pub trust: AdapterTrust,
}

/// Who may supply adapters: where packages may come from and whose signature they must carry.
/// An announcement arrives on a bus any local process can publish on, so without these the
/// package's own checks (hashes, finite weights, the probe run) are all that stand between a
/// path and the robot.
#[derive(Clone, Debug, Default)]
pub struct AdapterTrust {
    /// Packages load only from inside this folder (resolved, links followed).
    pub folder: Option<PathBuf>,
    /// Packages load only with a signature of the trainer's key ([`policy::signing`]).
    pub verifier: Option<AdapterVerifier>,
}

impl AdapterTrust {
    /// Whether the package at `dir` may be loaded: inside the folder, signed by the key.
    pub fn check(&self, dir: &Path) -> anyhow::Result<()> {
        if let Some(folder) = &self.folder {
            let resolved = dir
                .canonicalize()
                .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
            let allowed = folder
                .canonicalize()
                .map_err(|e| anyhow::anyhow!("adapter folder {}: {e}", folder.display()))?;
            anyhow::ensure!(
                resolved.starts_with(&allowed) && resolved != allowed,
                "{}: outside the adapter folder {} (packages load only from there)",
                dir.display(),
                allowed.display()
            );
        }
        if let Some(v) = &self.verifier {
            v.verify_package(dir, ADAPTER_MANIFEST)?;
        }
        Ok(())
    }
}

/// The serving thread's end of the loader.
pub struct Loader {
    jobs: Option<Sender<LoadJob>>,
    events: Receiver<LoaderEvent>,
    retire: Sender<Adapter>,
    thread: Option<JoinHandle<()>>,
}

fn package_key(dir: &Path) -> Option<(PathBuf, SystemTime)> {
    let meta = std::fs::metadata(dir.join(ADAPTER_MANIFEST)).ok()?;
    Some((dir.to_path_buf(), meta.modified().ok()?))
}

fn scan(watch: &Path) -> Vec<(PathBuf, SystemTime)> {
    let mut found: Vec<(PathBuf, SystemTime)> = std::fs::read_dir(watch)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
        .filter_map(|e| package_key(&e.path()))
        .collect();
    found.sort_by_key(|(p, t)| (*t, p.clone()));
    found
}

impl Loader {
    /// Starts the loader thread for `policy` (it builds its own probe runner first; an error
    /// there is returned).
    pub fn start(policy: PolicyPackage, cfg: LoaderConfig) -> anyhow::Result<Self> {
        let probe = PolicyRunner::new(&policy, cfg.threads)?;
        let (jobs_tx, jobs_rx) = channel::<LoadJob>();
        let (events_tx, events_rx) = channel::<LoaderEvent>();
        let (retire_tx, retire_rx) = channel::<Adapter>();
        let thread = std::thread::Builder::new()
            .name("inf-loader".into())
            .spawn(move || loader_loop(policy, probe, cfg, jobs_rx, events_tx, retire_rx))?;
        Ok(Self {
            jobs: Some(jobs_tx),
            events: events_rx,
            retire: retire_tx,
            thread: Some(thread),
        })
    }

    /// Queues a package for validation.
    pub fn request(&self, job: LoadJob) {
        if let Some(tx) = &self.jobs {
            let _ = tx.send(job);
        }
    }

    /// A report from the loader, if one is ready (never blocks).
    pub fn poll(&self) -> Option<LoaderEvent> {
        self.events.try_recv().ok()
    }

    /// Waits up to `timeout` for a report (for tools and tests, not the serving loop).
    pub fn wait(&self, timeout: Duration) -> Option<LoaderEvent> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Where retired adapters go to be dropped.
    pub fn retire_sender(&self) -> Sender<Adapter> {
        self.retire.clone()
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn loader_loop(
    policy: PolicyPackage,
    mut probe: PolicyRunner,
    cfg: LoaderConfig,
    jobs: Receiver<LoadJob>,
    events: Sender<LoaderEvent>,
    retire: Receiver<Adapter>,
) {
    let mut seen: HashSet<(PathBuf, SystemTime)> = cfg
        .watch
        .as_deref()
        .map(scan)
        .unwrap_or_default()
        .into_iter()
        .collect();
    let validate = |probe: &mut PolicyRunner, job: LoadJob| {
        let start = std::time::Instant::now();
        let r = cfg
            .trust
            .check(&job.path)
            .and_then(|()| {
                load_adapter(
                    &job.path,
                    &policy,
                    probe,
                    cfg.threads,
                    cfg.max_probe_velocity,
                )
            })
            .and_then(|a| match &job.sha256 {
                Some(want) if *want != a.sha256 => Err(anyhow::anyhow!(
                    "{}: manifest sha256 {} differs from the announced {want}",
                    job.path.display(),
                    a.sha256
                )),
                _ => Ok(a),
            });
        match r {
            Ok(adapter) => LoaderEvent::Ready {
                adapter: Box::new(adapter),
                path: job.path,
                took: start.elapsed(),
            },
            Err(e) => LoaderEvent::Rejected {
                path: job.path,
                reason: format!("{e:#}"),
            },
        }
    };
    loop {
        while retire.try_recv().is_ok() {}
        match jobs.recv_timeout(WATCH_PERIOD) {
            Ok(job) => {
                if events.send(validate(&mut probe, job)).is_err() {
                    return;
                }
            }
            Err(RecvTimeoutError::Disconnected) => return,
            Err(RecvTimeoutError::Timeout) => {}
        }
        if let Some(watch) = cfg.watch.as_deref() {
            for key in scan(watch) {
                if seen.insert(key.clone())
                    && events
                        .send(validate(
                            &mut probe,
                            LoadJob {
                                path: key.0,
                                sha256: None,
                            },
                        ))
                        .is_err()
                {
                    return;
                }
            }
        }
    }
}
