//! The paper's four tasks: their geometry, the workspace and where objects are placed.
//!
//! Frame: the robot base frame, z up, the table top at z = 0. The workspace is a 15 × 20 cm
//! rectangle (x × y) centred at [`WORKSPACE_CENTRE`]; each task's fixed target (box, cup,
//! marked spot, housing) stands at [`TARGET_POSITION`], beside it.

use nalgebra::Vector2;
use rand::Rng;

/// Centre of the 15 × 20 cm workspace on the table (x, y), m.
pub const WORKSPACE_CENTRE: [f64; 2] = [0.0, -0.70];
/// Workspace size along x, m.
pub const WORKSPACE_X: f64 = 0.15;
/// Workspace size along y, m.
pub const WORKSPACE_Y: f64 = 0.20;
/// Where each task's fixed target stands (x, y), m.
pub const TARGET_POSITION: [f64; 2] = [0.22, -0.70];

/// One of the paper's four tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TaskKind {
    /// Pick a 57 mm cube and place it into a fixed box (10 mm gripper clearance).
    PickPlace,
    /// Grasp a cup and pour into a fixed cup.
    Pouring,
    /// Grasp a cup lying on its side and stand it upright at a marked spot.
    CupUpright,
    /// Insert a round part into a housing (5 mm clearance).
    Insertion,
}

impl TaskKind {
    /// All four, in the paper's order.
    pub const ALL: [TaskKind; 4] = [
        TaskKind::PickPlace,
        TaskKind::Pouring,
        TaskKind::CupUpright,
        TaskKind::Insertion,
    ];

    /// The name used in episode files and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::PickPlace => "pick-place",
            TaskKind::Pouring => "pouring",
            TaskKind::CupUpright => "cup-upright",
            TaskKind::Insertion => "insertion",
        }
    }

    /// Parse a name from [`TaskKind::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s)
    }
}

/// Dimensions of a task's objects, m. Defaults are the paper's where it gives them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskGeometry {
    /// The task.
    pub kind: TaskKind,
    /// Width between the finger pads when the gripper is fully open (command 1.0).
    pub open_width: f64,
    /// Size of the cube (pick-and-place).
    pub cube: f64,
    /// Box (pick-and-place): inner side, wall height, wall thickness.
    pub box_inner: f64,
    /// Box wall height.
    pub box_wall_height: f64,
    /// Box wall thickness.
    pub box_wall: f64,
    /// Grasped cup (pouring, uprighting): outer radius, height.
    pub cup_radius: f64,
    /// Grasped cup height.
    pub cup_height: f64,
    /// Fixed target cup (pouring): outer radius, height.
    pub target_cup_radius: f64,
    /// Fixed target cup height.
    pub target_cup_height: f64,
    /// Radius of the marked spot (uprighting) within which the cup must stand.
    pub spot_radius: f64,
    /// Round part (insertion): radius, height.
    pub part_radius: f64,
    /// Round part height.
    pub part_height: f64,
    /// Housing bore radius (part radius + half the diametral clearance).
    pub bore_radius: f64,
    /// Housing outer radius, height and floor.
    pub housing_radius: f64,
    /// Housing height.
    pub housing_height: f64,
    /// Housing floor thickness (the bore depth is height − floor).
    pub housing_floor: f64,
}

impl TaskGeometry {
    /// The paper's geometry for a task.
    pub fn paper(kind: TaskKind) -> Self {
        let cube = 0.057;
        let part_radius = 0.015;
        Self {
            kind,
            open_width: match kind {
                // 10 mm clearance between the cube and the open gripper.
                TaskKind::PickPlace => cube + 0.010,
                TaskKind::Pouring | TaskKind::CupUpright => 0.085,
                TaskKind::Insertion => 2.0 * part_radius + 0.010,
            },
            cube,
            box_inner: 0.110,
            box_wall_height: 0.045,
            box_wall: 0.008,
            cup_radius: 0.036,
            cup_height: 0.095,
            target_cup_radius: 0.045,
            target_cup_height: 0.100,
            spot_radius: 0.020,
            part_radius,
            part_height: 0.060,
            // 5 mm diametral clearance between part and housing.
            bore_radius: part_radius + 0.0025,
            housing_radius: 0.040,
            housing_height: 0.045,
            housing_floor: 0.010,
        }
    }

    /// The pouring task's out-of-distribution variant: a shorter cup.
    pub fn with_short_cup(mut self) -> Self {
        self.cup_height = 0.065;
        self
    }
}

/// Where the manipulated object starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Position on the table (x, y), m.
    pub xy: Vector2<f64>,
    /// Rotation about the vertical, rad.
    pub yaw: f64,
}

impl Placement {
    /// A placement at `xy` with zero yaw.
    pub fn at(x: f64, y: f64) -> Self {
        Self {
            xy: Vector2::new(x, y),
            yaw: 0.0,
        }
    }

    /// Whether it lies inside the 15 × 20 cm workspace.
    pub fn in_workspace(&self) -> bool {
        (self.xy.x - WORKSPACE_CENTRE[0]).abs() <= WORKSPACE_X / 2.0 + 1e-9
            && (self.xy.y - WORKSPACE_CENTRE[1]).abs() <= WORKSPACE_Y / 2.0 + 1e-9
    }
}

/// A uniformly random placement inside the workspace, yaw within ±`max_yaw`.
pub fn random_placement(rng: &mut impl Rng, max_yaw: f64) -> Placement {
    let x = WORKSPACE_CENTRE[0] + (rng.random::<f64>() - 0.5) * WORKSPACE_X;
    let y = WORKSPACE_CENTRE[1] + (rng.random::<f64>() - 0.5) * WORKSPACE_Y;
    let yaw = (rng.random::<f64>() * 2.0 - 1.0) * max_yaw;
    Placement {
        xy: Vector2::new(x, y),
        yaw,
    }
}

/// Where demonstrations are placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spread {
    /// Uniformly at random in the workspace, each independently.
    Random,
    /// One in each cell of a lattice over the workspace (cols × rows with about square
    /// cells; 8 demonstrations: 2 along x × 4 along y), at a random point of the middle half
    /// of its cell (along each side): spread over the whole workspace, as a person
    /// demonstrating would spread them.
    Lattice,
    /// A rank-1 lattice: demonstration k of n lies in strip k of n along y and in strip
    /// (k·s mod n) along x (s the step nearest n/φ that is coprime with n), at a random point
    /// of the middle half of its strip on each axis. Every demonstration has an x and a y of
    /// its own, so the policy sees n positions along each axis (the 2 × 4 lattice shows 2 along
    /// x: nothing in its data says how to grasp between them), edges included.
    Stagger,
}

impl Spread {
    /// Every spread, in the order `--spread` lists them.
    pub const ALL: [Spread; 3] = [Spread::Random, Spread::Lattice, Spread::Stagger];

    /// The name on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Spread::Random => "random",
            Spread::Lattice => "lattice",
            Spread::Stagger => "stagger",
        }
    }

    /// Parse a name from [`Spread::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }
}

/// The placement of demonstration `k` of `count` under `spread`, drawing from `rng`.
pub fn demo_placement(spread: Spread, k: usize, count: usize, rng: &mut impl Rng) -> Placement {
    match spread {
        Spread::Random => random_placement(rng, 0.0),
        Spread::Lattice => {
            let n = count.max(1) as f64;
            let cols = (n * WORKSPACE_X / WORKSPACE_Y).sqrt().round().max(1.0) as usize;
            let rows = count.max(1).div_ceil(cols);
            let (row, col) = ((k % count.max(1)) / cols, k % cols);
            cell_point((col, cols), (row, rows), rng)
        }
        Spread::Stagger => {
            let n = count.max(1);
            let step = stagger_step(n);
            let (row, col) = (k % n, (k % n) * step % n);
            cell_point((col, n), (row, n), rng)
        }
    }
}

/// A random point of the middle half (along each side) of cell `(col, row)` of a `cols × rows`
/// division of the workspace; x is drawn before y.
fn cell_point(
    (col, cols): (usize, usize),
    (row, rows): (usize, usize),
    rng: &mut impl Rng,
) -> Placement {
    let x = WORKSPACE_CENTRE[0] - WORKSPACE_X / 2.0
        + (col as f64 + 0.25 + 0.5 * rng.random::<f64>()) * WORKSPACE_X / cols as f64;
    let y = WORKSPACE_CENTRE[1] - WORKSPACE_Y / 2.0
        + (row as f64 + 0.25 + 0.5 * rng.random::<f64>()) * WORKSPACE_Y / rows as f64;
    Placement::at(x, y)
}

/// The x-strip step of [`Spread::Stagger`] for `n` demonstrations: the integer nearest n/φ
/// that is coprime with n (so k ↦ k·step mod n visits every strip once), 1 for n ≤ 2.
pub fn stagger_step(n: usize) -> usize {
    fn gcd(a: usize, b: usize) -> usize {
        if b == 0 { a } else { gcd(b, a % b) }
    }
    let target = n as f64 / 1.618_033_988_749_895;
    (1..n.max(2))
        .filter(|&s| gcd(s, n) == 1)
        .min_by(|a, b| {
            (*a as f64 - target)
                .abs()
                .total_cmp(&(*b as f64 - target).abs())
        })
        .unwrap_or(1)
}

/// The paper's evaluation grid: 6 × 5 = 30 positions spanning the workspace (6 along y, the
/// 20 cm side; 5 along x), row by row.
pub fn grid_placements() -> Vec<Placement> {
    let mut out = Vec::with_capacity(30);
    for i in 0..6 {
        for j in 0..5 {
            let y = WORKSPACE_CENTRE[1] - WORKSPACE_Y / 2.0 + WORKSPACE_Y * i as f64 / 5.0;
            let x = WORKSPACE_CENTRE[0] - WORKSPACE_X / 2.0 + WORKSPACE_X * j as f64 / 4.0;
            out.push(Placement::at(x, y));
        }
    }
    out
}

/// A random out-of-distribution placement 3–5 cm outside the workspace edge (on the side away
/// from the target, so the object stays reachable and clear of it).
pub fn ood_placement(rng: &mut impl Rng) -> Placement {
    let d = 0.03 + 0.02 * rng.random::<f64>();
    let side = rng.random_range(0..3);
    let u = rng.random::<f64>() - 0.5;
    let (x, y) = match side {
        0 => (
            WORKSPACE_CENTRE[0] - WORKSPACE_X / 2.0 - d,
            WORKSPACE_CENTRE[1] + u * WORKSPACE_Y,
        ),
        1 => (
            WORKSPACE_CENTRE[0] + u * WORKSPACE_X,
            WORKSPACE_CENTRE[1] - WORKSPACE_Y / 2.0 - d,
        ),
        _ => (
            WORKSPACE_CENTRE[0] + u * WORKSPACE_X,
            WORKSPACE_CENTRE[1] + WORKSPACE_Y / 2.0 + d,
        ),
    };
    Placement::at(x, y)
}
