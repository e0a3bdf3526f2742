//! The command lines of `scene-demos` and `scene-anchors` (in the library, so that whoever
//! starts them can check the command line it builds against them).

use crate::evaluation::PolicyTaskArgs;
use std::path::PathBuf;

/// Record expert demonstrations (simulated clock) in the episode format.
#[derive(Debug, clap::Parser)]
pub struct SceneDemosArgs {
    /// Task: pick-place, pouring, cup-upright, insertion, or all.
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Demonstrations per task.
    #[arg(long, default_value_t = 8)]
    pub count: usize,
    /// Seed (placements, the expert's variety, camera noise).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (one sub-folder per task).
    #[arg(long, default_value = "data/demos")]
    pub out: PathBuf,
    /// Where the demonstrations are placed: `random` (each uniformly in the workspace),
    /// `lattice` (one per cell of a lattice over the workspace, at a random point of it) or
    /// `stagger` (a rank-1 lattice: each demonstration in a strip of its own along x and
    /// along y).
    #[arg(long, default_value = "random", value_parser = ["random", "lattice", "stagger"])]
    pub spread: String,
    /// How the expert varies between demonstrations: `person` (speed, heights, swing, pause,
    /// depth and wrist yaw drawn per demonstration) or `steady` (one nominal way, only the
    /// small aiming errors drawn).
    #[arg(long, default_value = "person", value_parser = ["person", "steady"])]
    pub variety: String,
    /// How the expert times its moves: `free` (each move the time its style gives it, up to
    /// about 0.47 m/s, above the control loop's 0.25 m/s envelope; the bundled policies'
    /// demonstrations) or `robot` (every move within the envelope's speeds and half its
    /// accelerations, after a 0.3 s wait at the start).
    #[arg(long, default_value = "free", value_parser = ["free", "robot"])]
    pub pace: String,
}

/// Record successful uncorrected rollouts of a policy (FlowCorrect's anchors).
#[derive(Debug, clap::Parser)]
pub struct SceneAnchorsArgs {
    /// The policy package and the task it runs.
    #[command(flatten)]
    pub policy: PolicyTaskArgs,
    /// Anchor rollouts to keep.
    #[arg(long, default_value_t = 15)]
    pub count: usize,
    /// Leave out the grid cells within 2 cm of this position (x y, m): the one being corrected.
    #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true)]
    pub exclude_near: Option<Vec<f64>>,
    /// Seed of the scenes and of inference's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}
