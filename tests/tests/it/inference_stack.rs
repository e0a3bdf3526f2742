//! The harness of the inference process tests: the process started on a fixture policy with
//! a scripted rt-loop peer (`inference::peer`), the scene it is fed, and one request tick.

use inference::observation::ObservationHistory;
use inference::peer::Peer;
use integration_tests::{ChildGuard, binary};
use policy::fixture::{FixtureSize, PolicyFixture, write_policy};
use shm_types::camera_to_inference::PointCloud;
use shm_types::clock::monotonic_now_ns;
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::inference_to_tools::{InferenceStatus, ServingState};
use shm_types::rt_to_inference::{ChunkRequest, RobotState};
use shm_types::trainer_to_inference::AdapterCommand;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) const SIZE: FixtureSize = FixtureSize {
    points_per_frame: 32,
    cond_dim: 32,
    hidden_dim: 48,
    trunk_blocks: 1,
};
pub(crate) const TICK: Duration = Duration::from_millis(50);
/// How long a request waits for its chunk before it counts as lost (and the chunk's start
/// time after the request): far beyond any scheduling delay, so a lost chunk is a real one.
pub(crate) const DEADLINE: Duration = Duration::from_secs(5);

pub(crate) struct Stack {
    pub(crate) root: PathBuf,
    pub(crate) prefix: String,
    pub(crate) stderr: PathBuf,
    pub(crate) child: ChildGuard,
    pub(crate) peer: Peer,
    pub(crate) fx: PolicyFixture,
    // Last: the folder goes after the process that writes into it.
    pub(crate) _tmp: tempfile::TempDir,
}

impl Stack {
    pub(crate) fn start(
        name: &str,
        setup: impl FnOnce(&Path, &PolicyFixture) -> Vec<String>,
    ) -> Self {
        let tmp = tempfile::Builder::new()
            .prefix(&format!("fc-inference-ipc-{name}-"))
            .tempdir()
            .unwrap();
        let root = tmp.path().to_path_buf();
        std::fs::create_dir_all(root.join("watch")).unwrap();
        let fx = write_policy(&root.join("policy"), 21, SIZE).unwrap();
        let extra = setup(&root, &fx);
        let prefix = format!("fc-test-{name}-{}", std::process::id());
        let bin = binary("inference");
        assert!(
            bin.is_file(),
            "{} missing: build it first (cargo build -p inference)",
            bin.display()
        );
        let stderr = root.join("stderr.log");
        let mut cmd = Command::new(bin);
        cmd.args([
            "--policy",
            root.join("policy").to_str().unwrap(),
            "--service-prefix",
            &prefix,
        ])
        .args([
            "--record",
            root.join("records").to_str().unwrap(),
            "--status-every-s",
            "0",
            "--seed",
            "5",
        ])
        .args(&extra)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).unwrap());
        // Subscribed before the process starts: its first status sample is its readiness.
        let peer = Peer::open(&prefix).unwrap();
        let mut child = ChildGuard::spawn(&mut cmd).unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let status = peer.latest_status().unwrap();
            if status.and_then(|s| s.serving_state()) == Some(ServingState::Serving) {
                break;
            }
            let ended = child.0.try_wait().unwrap().is_some();
            assert!(
                !ended && Instant::now() < deadline,
                "inference did not report ready: {}",
                std::fs::read_to_string(&stderr).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Self {
            root,
            prefix,
            stderr,
            child,
            peer,
            fx,
            _tmp: tmp,
        }
    }

    /// Waits up to 5 s for a status sample that satisfies `want`.
    pub(crate) fn status_where(&self, want: impl Fn(&InferenceStatus) -> bool) -> InferenceStatus {
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(s) = self.peer.latest_status().unwrap() {
                if want(&s) {
                    return s;
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("no such status sample; the last was {last:?}");
    }

    pub(crate) fn log(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Stops the process with SIGTERM (a clean shutdown that closes the episode file).
    pub(crate) fn stop(&mut self) {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(self.child.0.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("inference did not stop on SIGTERM");
    }
}

/// The scene at tick `k`: one robot state and one cloud, stamped `t_ns`.
pub(crate) fn scene(k: u64, t_ns: u64) -> (RobotState, Box<PointCloud>) {
    let s = k as f64 * 0.01;
    let state = RobotState {
        header: Header::new(k + 1, t_ns),
        tcp_pose: [
            0.45 + 0.1 * s.sin(),
            0.05 * s.cos(),
            0.25,
            3.0,
            0.2 * s,
            0.1,
        ],
        gripper: (0.5 + 0.3 * s.sin()).clamp(0.0, 1.0),
        ..RobotState::default()
    };
    let mut cloud = Box::new(PointCloud {
        header: Header::new(k + 1, t_ns),
        count: 400 + (k % 50) as u32,
        ..PointCloud::default()
    });
    for (i, p) in cloud
        .points
        .iter_mut()
        .enumerate()
        .take(cloud.count as usize)
    {
        let a = i as f32 * 0.37 + k as f32 * 0.05;
        *p = [
            0.5 + 0.15 * a.cos(),
            0.2 * a.sin(),
            0.02 + 0.001 * (i % 97) as f32,
        ];
    }
    (state, cloud)
}

/// One tick: publish the scene, request a chunk due [`DEADLINE`] later, and wait for it.
pub(crate) fn tick(
    peer: &Peer,
    hist: &mut ObservationHistory,
    k: u64,
) -> (ChunkRequest, Option<ActionChunk>, Duration) {
    let t = monotonic_now_ns();
    let (state, cloud) = scene(k, t);
    hist.push_state(&state);
    hist.push_cloud(&cloud);
    peer.robot_state(&state).unwrap();
    peer.point_cloud(&cloud).unwrap();
    let req = ChunkRequest {
        header: Header::new(k + 1, t),
        request_seq: k + 1,
        start_stamp_ns: t + DEADLINE.as_nanos() as u64,
        observation_stamp_ns: t,
        episode: 1,
    };
    let sent = Instant::now();
    peer.request(&req).unwrap();
    let chunk = peer.next_chunk(DEADLINE).unwrap();
    (req, chunk, sent.elapsed())
}

pub(crate) fn load_cmd(dir: &Path, version: u32, sha_hex: &str) -> AdapterCommand {
    let mut sha = [0u8; 32];
    sha.copy_from_slice(&hex_decode(sha_hex));
    AdapterCommand::load(dir.to_str().unwrap(), version, sha).unwrap()
}

pub(crate) fn hex_decode(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}
