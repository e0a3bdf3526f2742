//! The demo's command line.

use std::path::PathBuf;

/// Who sends the nudges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TeacherKind {
    /// The scripted teacher: watches the scene and nudges like a person with a VR controller.
    Scripted,
    /// A person, through the keyboard nudge tool (`nudge-keyboard`) in this terminal.
    Keyboard,
}

/// The main job: the whole FlowCorrect stack live on loopback.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "flowcorrect-demo",
    version,
    about = "Run, nudge, learn, swap, succeed: the FlowCorrect stack live on the simulator"
)]
pub struct DemoOptions {
    /// Only verify the set-up (ONNX Runtime, binaries) and exit.
    #[arg(long)]
    pub check: bool,
    /// Who nudges: the scripted teacher or a person at the keyboard.
    #[arg(long, value_enum, default_value_t = TeacherKind::Scripted)]
    pub teacher: TeacherKind,
    /// Drive a real UR controller at HOST instead of the simulator (uses the safety envelope
    /// of the rt-loop configuration; you are asked to confirm).
    #[arg(long, value_name = "HOST")]
    pub robot: Option<String>,
    /// rt-loop configuration file (TOML; defaults to `rt-loop/rt-loop.toml` when present).
    #[arg(long)]
    pub rt_config: Option<PathBuf>,
    /// Folder of the run (logs, recordings, packages) and its report.
    #[arg(long, default_value = "demo-output")]
    pub out: PathBuf,
    /// Base policy package to use (default: the bundled one, else one trained on the spot).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Folder holding the built binaries (default: the folder of this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// A shorter story: one rollout per position before the adapter instead of five, two
    /// after it instead of five (and a shorter base-policy training when one is trained).
    #[arg(long)]
    pub short: bool,
    /// Longest rollout, s.
    #[arg(long, default_value_t = 20.0)]
    pub episode_s: f64,
    /// Corrected rollouts at the hard position.
    #[arg(long)]
    pub corrected: Option<usize>,
    /// Rollouts per position before the adapter (default: 5; 1 with `--short`).
    #[arg(long)]
    pub rollouts: Option<usize>,
    /// Rollouts per position with the adapter (default: 5; 2 with `--short`).
    #[arg(long)]
    pub after: Option<usize>,
    /// Anchor rollouts (successful, uncorrected) of the base policy to record across the grid
    /// in simulation before the story, for the trainer (default 15, 0 with
    /// `--robot`: simulated point clouds are no anchors for a real camera).
    #[arg(long)]
    pub anchors: Option<usize>,
    /// Object position where the base policy fails (x y, m, robot base frame).
    #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true)]
    pub hard: Option<Vec<f64>>,
    /// Object position where the base policy already succeeds (x y, m).
    #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true)]
    pub easy: Option<Vec<f64>>,
    /// Seed of the scene, the teacher and inference's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The trainer's configuration file (TOML, the keys `trainer correct --help` lists): its
    /// settings (epochs, rank, learning rate, …) replace the defaults; the demo still sets the
    /// data, base policy, output and progress paths.
    #[arg(long, value_name = "FILE")]
    pub trainer_config: Option<PathBuf>,
    /// No live status line (one line per second instead; for logs).
    #[arg(long)]
    pub plain: bool,
}

impl DemoOptions {
    /// Corrected rollouts to run.
    pub fn corrected_rollouts(&self) -> usize {
        self.corrected.unwrap_or(8)
    }

    /// Anchor rollouts to record.
    pub fn anchor_rollouts(&self) -> usize {
        self.anchors
            .unwrap_or(if self.robot.is_some() { 0 } else { 15 })
    }

    /// Rollouts per position before the adapter.
    pub fn rollouts_per_position(&self) -> usize {
        self.rollouts.unwrap_or(if self.short { 1 } else { 5 })
    }

    /// Rollouts per position with the adapter.
    pub fn after_rollouts(&self) -> usize {
        self.after.unwrap_or(if self.short { 2 } else { 5 })
    }

    /// The hard position.
    pub fn hard_xy(&self) -> [f64; 2] {
        match &self.hard {
            Some(v) if v.len() == 2 => [v[0], v[1]],
            // Grid cell 28, the workspace's near edge: the bundled policy closes its gripper
            // beside the cube there (0/10 on the grid), the scripted teacher's nudges fix it
            // (10/10 with the teacher, `teacher-rescue --cells 28`).
            _ => [0.0375, -0.60],
        }
    }

    /// The easy position.
    pub fn easy_xy(&self) -> [f64; 2] {
        match &self.easy {
            Some(v) if v.len() == 2 => [v[0], v[1]],
            // Grid cell 11: the bundled policy succeeds there 10/10 on the grid.
            _ => [-0.0375, -0.72],
        }
    }
}
