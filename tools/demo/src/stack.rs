//! The command lines of the stack's processes, as the demo starts them, and the binaries they
//! need.

use super::supervisor::ProcessSpec;
use std::path::{Path, PathBuf};

/// Ports and names of one run.
#[derive(Clone, Debug)]
pub struct RunLayout {
    /// Folder of the binaries.
    pub bin_dir: PathBuf,
    /// Folder of the run.
    pub run_dir: PathBuf,
    /// iceoryx2 service prefix (unique per run).
    pub prefix: String,
    /// Added to the simulator's standard ports.
    pub port_offset: u16,
    /// UDP port rt-loop takes nudges on (loopback).
    pub nudge_port: u16,
    /// Task name.
    pub task: String,
    /// The trainer's configuration file (`trainer correct --config`), when one is given: its
    /// keys replace the defaults, the demo's own flags (data, base, out, task, progress) still
    /// apply.
    pub trainer_config: Option<PathBuf>,
}

/// What a run writes into its folder; [`set_aside_previous_run`] moves these, and only these.
pub const RUN_ENTRIES: [&str; 6] = [
    "recordings",
    "adapters",
    "logs",
    "report",
    "demonstrations",
    "trainer-progress.json",
];

/// Moves what an earlier run wrote into `run_dir` ([`RUN_ENTRIES`]) aside, into a new sibling
/// folder `<run_dir>.<unix seconds>` (with a counter when that exists too), so that a new run
/// starts without it: the trainer reads every episode of the folder and the join takes
/// inference's record of an episode by its number, so a previous run's files would mix into
/// this run's data. Nothing is deleted, and other files in `run_dir` (a trainer configuration,
/// say) stay where they are. The new folder when something was moved, `None` when nothing was
/// there.
pub fn set_aside_previous_run(run_dir: &Path) -> std::io::Result<Option<PathBuf>> {
    let present: Vec<&str> = RUN_ENTRIES
        .into_iter()
        .filter(|e| run_dir.join(e).symlink_metadata().is_ok())
        .collect();
    if present.is_empty() {
        return Ok(None);
    }
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let name = run_dir
        .file_name()
        .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    let to = (0..1000)
        .map(|k| {
            let suffix = if k == 0 {
                format!("{secs}")
            } else {
                format!("{secs}-{k}")
            };
            run_dir.with_file_name(format!("{name}.{suffix}"))
        })
        .find(|p| std::fs::create_dir(p).is_ok())
        .ok_or_else(|| {
            std::io::Error::other(format!(
                "{}: no free name to move the previous run to",
                run_dir.display()
            ))
        })?;
    for e in present {
        std::fs::rename(run_dir.join(e), to.join(e))?;
    }
    Ok(Some(to))
}

/// Nice value of the trainer beside the live stack: below inference and the scene, so chunks
/// stay on time, yet a share it finishes on (SCHED_IDLE starved it on 2 cores).
pub const TRAINER_NICE: i32 = 5;

/// The demo's run-time guard on adapted chunks (`inference --guard-distance-m`): an adapter
/// whose chunk would take the arm more than 25 cm from where it is, or puts two rows 0.1 s
/// apart more than 25 cm apart, is rolled back: beyond what a working adapter asks for. The
/// bundled policy's own base chunks put consecutive rows up to 15 cm apart (`episode-table
/// --chunks` over a main-job run's recordings); the trajectory generator and the envelope, not
/// the guard, keep the robot within its speed limits.
pub const GUARD_DISTANCE_M: f32 = 0.25;

/// Binaries the whole story needs.
pub const STACK_BINARIES: [&str; 6] = [
    "ur-sim",
    "rt-loop",
    "inference",
    "trainer",
    "scene-demos",
    "scene-anchors",
];

impl RunLayout {
    /// A layout of a new run: a unique service prefix, simulator ports and a nudge port that
    /// are free now, no trainer configuration.
    pub fn fresh(bin_dir: PathBuf, run_dir: PathBuf, task: &str) -> Self {
        Self {
            bin_dir,
            run_dir,
            prefix: super::shm_cleanup::unique_prefix(),
            port_offset: free_port_offset(),
            nudge_port: free_udp_port(),
            task: task.into(),
            trainer_config: None,
        }
    }

    /// The simulator's dashboard address. It binds the dashboard last of its ports, so once a
    /// connection there is accepted the RTDE and script ports are open too.
    pub fn simulator_dashboard(&self) -> std::net::SocketAddr {
        std::net::SocketAddr::from(([127, 0, 0, 1], 29_999 + self.port_offset))
    }

    /// Path of a binary.
    pub fn bin(&self, name: &str) -> PathBuf {
        self.bin_dir.join(name)
    }

    /// Binaries of `STACK_BINARIES` that are not built.
    pub fn missing_binaries(&self) -> Vec<&'static str> {
        self.missing(&STACK_BINARIES)
    }

    /// Those of `names` that are not built.
    pub fn missing(&self, names: &[&'static str]) -> Vec<&'static str> {
        names
            .iter()
            .copied()
            .filter(|b| !self.bin(b).is_file())
            .collect()
    }

    /// Where inference writes its per-chunk records.
    pub fn inference_records(&self) -> PathBuf {
        self.run_dir.join("recordings").join("inference")
    }

    /// Where rt-loop writes episode `n`.
    pub fn rt_records(&self, n: u64) -> PathBuf {
        self.run_dir
            .join("recordings")
            .join("rt-loop")
            .join(format!("episode-{n}"))
    }

    /// The joined episodes (the trainer's data folder).
    pub fn episodes(&self) -> PathBuf {
        self.run_dir.join("recordings").join("episodes")
    }

    /// The folder of adapter packages.
    pub fn adapters(&self) -> PathBuf {
        self.run_dir.join("adapters")
    }

    /// The simulator, its arm at rest with the TCP at the scene's home pose (where every
    /// demonstration starts).
    pub fn ur_sim(&self) -> ProcessSpec {
        let home = tabletop::expert::home_pose().to_rtde();
        let mut spec = ProcessSpec::new(
            "ur-sim",
            self.bin("ur-sim"),
            &[
                "--port-offset",
                &self.port_offset.to_string(),
                "--lock-memory",
                "--home-tcp",
            ],
        );
        spec.args.extend(home.iter().map(|v| format!("{v}")));
        // Just below rt-loop's default 80: the controller's 125 Hz stream must not stall
        // behind builds or training on a small machine.
        spec.realtime_priority = Some(70);
        spec
    }

    /// rt-loop for episode `n` against `host` (the simulator's ports when `simulated`).
    pub fn rt_loop(
        &self,
        n: u64,
        host: &str,
        simulated: bool,
        config: Option<&Path>,
    ) -> ProcessSpec {
        let mut spec = ProcessSpec::new(&format!("rt-loop-{n}"), self.bin("rt-loop"), &[]);
        let mut a: Vec<String> = Vec::new();
        if let Some(c) = config {
            a.extend(["--config".into(), c.display().to_string()]);
        }
        a.extend(["--robot-host".into(), host.into()]);
        if simulated {
            a.extend(["--rtde-port".into(), (30004 + self.port_offset).to_string()]);
            a.extend([
                "--script-port".into(),
                (30002 + self.port_offset).to_string(),
            ]);
        }
        a.extend([
            "--nudge-listen".into(),
            format!("127.0.0.1:{}", self.nudge_port),
        ]);
        a.extend(["--service-prefix".into(), self.prefix.clone()]);
        a.extend([
            "--record-dir".into(),
            self.rt_records(n).display().to_string(),
        ]);
        a.extend(["--task".into(), self.task.clone()]);
        a.extend(["--episode".into(), n.to_string()]);
        spec.args = a;
        spec
    }

    /// Inference serving `policy`, with the run-time guard on adapted chunks at
    /// [`GUARD_DISTANCE_M`].
    pub fn inference(&self, policy: &Path, seed: u64) -> ProcessSpec {
        ProcessSpec::new(
            "inference",
            self.bin("inference"),
            &[
                "--policy",
                &policy.display().to_string(),
                "--record",
                &self.inference_records().display().to_string(),
                "--service-prefix",
                &self.prefix,
                "--seed",
                &seed.to_string(),
                "--status-every-s",
                "1",
                "--guard-distance-m",
                &GUARD_DISTANCE_M.to_string(),
            ],
        )
    }

    /// The trainer's progress file ([`shm_types::trainer_progress`]).
    pub fn trainer_progress(&self) -> PathBuf {
        self.run_dir.join("trainer-progress.json")
    }

    /// The trainer: an adapter from the run's episodes, written to `out` with its progress
    /// in [`Self::trainer_progress`], no anchors from episodes labelled `no_anchor_label`
    /// (the condition being corrected); the story announces it once a rollout is running.
    pub fn trainer_correct(&self, policy: &Path, out: &Path, no_anchor_label: &str) -> ProcessSpec {
        let mut spec = ProcessSpec::new(
            "trainer-correct",
            self.bin("trainer"),
            &[
                "correct",
                "--data",
                &self.episodes().display().to_string(),
                "--base",
                &policy.display().to_string(),
                "--out",
                &out.display().to_string(),
                "--task",
                &self.task,
                "--progress",
                &self.trainer_progress().display().to_string(),
                "--no-anchor-label",
                no_anchor_label,
            ],
        );
        if let Some(c) = &self.trainer_config {
            spec.args
                .extend(["--config".into(), c.display().to_string()]);
        }
        spec.nice = Some(TRAINER_NICE);
        spec
    }

    /// Anchor rollouts of `policy` (simulated clock) across the grid, away from `hard`.
    pub fn scene_anchors(
        &self,
        policy: &Path,
        count: usize,
        hard: [f64; 2],
        seed: u64,
        out: &Path,
    ) -> ProcessSpec {
        ProcessSpec::new(
            "scene-anchors",
            self.bin("scene-anchors"),
            &[
                "--policy",
                &policy.display().to_string(),
                "--task",
                &self.task,
                "--count",
                &count.to_string(),
                "--exclude-near",
                &hard[0].to_string(),
                &hard[1].to_string(),
                "--seed",
                &seed.to_string(),
                "--out",
                &out.display().to_string(),
            ],
        )
    }

    /// Expert demonstrations for training a base policy on the spot, recorded as the bundled
    /// policies' were.
    pub fn scene_demos(&self, count: usize, seed: u64, out: &Path) -> ProcessSpec {
        ProcessSpec::new(
            "scene-demos",
            self.bin("scene-demos"),
            &[
                "--task",
                &self.task,
                "--count",
                &count.to_string(),
                "--seed",
                &seed.to_string(),
                // The bundled policies' recipe (`policies/README.md`).
                "--spread",
                "lattice",
                "--variety",
                "steady",
                "--out",
                &out.display().to_string(),
            ],
        )
    }

    /// `trainer base` on the demonstrations in `demos`.
    pub fn trainer_base(&self, demos: &Path, out: &Path, epochs: Option<usize>) -> ProcessSpec {
        let mut spec = ProcessSpec::new(
            "trainer-base",
            self.bin("trainer"),
            &[
                "base",
                "--task",
                &self.task,
                "--demos",
                &demos.display().to_string(),
                "--out",
                &out.display().to_string(),
            ],
        );
        if let Some(e) = epochs {
            spec.args.extend(["--epochs".into(), e.to_string()]);
        }
        spec
    }

    /// The keyboard nudge tool, sending to rt-loop.
    pub fn nudge_keyboard(&self) -> ProcessSpec {
        ProcessSpec::new(
            "nudge-keyboard",
            self.bin("nudge-keyboard"),
            &["--to", &format!("127.0.0.1:{}", self.nudge_port)],
        )
    }
}

/// First port [`free_udp_port`] tries; it tries upwards in steps of 10, staying below
/// [`EPHEMERAL_START`].
const NUDGE_PORT_BASE: u16 = 30110;
/// Where Linux's default range of ephemeral ports begins (`net.ipv4.ip_local_port_range`).
const EPHEMERAL_START: u16 = 32768;

/// A UDP port free on loopback now, below the kernel's ephemeral ports, for rt-loop's nudge
/// input in every rollout of the run. A port from the ephemeral range is free again between
/// two rt-loop runs, and any socket bound to port 0 meanwhile can be handed it: a fresh-clone
/// run of the main job lost a try of a rollout so, rt-loop failing to start with "Address
/// already in use". The process id picks the first candidate, so two demos started together
/// try different ports.
pub fn free_udp_port() -> u16 {
    let first = NUDGE_PORT_BASE + (std::process::id() % 10) as u16;
    (first..EPHEMERAL_START)
        .step_by(10)
        .find(|p| std::net::UdpSocket::bind(("127.0.0.1", *p)).is_ok())
        .unwrap_or(NUDGE_PORT_BASE)
}

/// A port offset whose simulator ports (29999, 30002–30004 + offset) are free now.
pub fn free_port_offset() -> u16 {
    for k in 1..200u16 {
        let off = k * 10 + (std::process::id() % 10) as u16;
        let free = [29999u16, 30001, 30002, 30003, 30004]
            .iter()
            .all(|p| std::net::TcpListener::bind(("127.0.0.1", p + off)).is_ok());
        if free {
            return off;
        }
    }
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nudge_port_lies_below_the_ephemeral_ports_and_skips_a_taken_one() {
        let first = free_udp_port();
        assert!(first < EPHEMERAL_START, "{first}");
        assert_eq!(
            (first - NUDGE_PORT_BASE) % 10,
            (std::process::id() % 10) as u16
        );
        let held = std::net::UdpSocket::bind(("127.0.0.1", first)).unwrap();
        let next = free_udp_port();
        assert!(
            next != first && next < EPHEMERAL_START,
            "{first} then {next}"
        );
        assert!(std::net::UdpSocket::bind(("127.0.0.1", next)).is_ok());
        drop(held);
    }
}
