//! Expert episodes in the simulated-clock world, recorded as demonstrations in the episode
//! format (observations and executed actions at 10 Hz).

use super::{SimWorld, WorldConfig, sub_seed};
use rand::SeedableRng;
use rand::rngs::StdRng;
use shm_types::dims::{ACTION_PERIOD_NS, CONTROL_PERIOD_NS};
use shm_types::episode::{
    EpisodeError, EpisodeKind, EpisodeMeta, EpisodeWriter, ObservationRecord, Outcome, StepRecord,
};
use std::path::{Path, PathBuf};
use tabletop::expert::{Pace, Style, Variety, home_pose, plan};
use tabletop::judge::Judgement;
use tabletop::scene::SceneEvents;
use tabletop::task::{Spread, TaskGeometry, demo_placement};

/// How long the world runs on after the expert's last keyframe, so released objects settle, ns.
pub const SETTLE_NS: u64 = 500_000_000;

/// The result of one expert episode.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoRun {
    /// Success by the task's rule at the end.
    pub judgement: Judgement,
    /// Simulated duration, ns.
    pub duration_ns: u64,
    /// The style the expert drew.
    pub style: Style,
    /// Measured TCP positions at 10 Hz.
    pub path: Vec<[f64; 3]>,
    /// What happened in the scene.
    pub events: SceneEvents,
    /// Observation frames produced (10 Hz).
    pub observations: usize,
}

/// Run the expert once in a fresh world; with a writer, record the observations and executed
/// actions at 10 Hz. With `style` `None` the expert draws a person's variety from the world's
/// seed.
pub fn run_expert(
    cfg: WorldConfig,
    style: Option<Style>,
    writer: Option<&mut EpisodeWriter>,
) -> Result<DemoRun, EpisodeError> {
    let style = style.unwrap_or_else(|| drawn_style(&cfg, Variety::Person));
    run_expert_styled(cfg, style, writer)
}

/// The style the expert of a world seeded `cfg.seed` draws with `variety`.
pub fn drawn_style(cfg: &WorldConfig, variety: Variety) -> Style {
    Style::draw_with(
        cfg.geometry.kind,
        variety,
        &mut StdRng::seed_from_u64(sub_seed(cfg.seed, 2)),
    )
}

/// [`run_expert`] with the style given.
fn run_expert_styled(
    cfg: WorldConfig,
    style: Style,
    mut writer: Option<&mut EpisodeWriter>,
) -> Result<DemoRun, EpisodeError> {
    let mut world = SimWorld::new(cfg);
    let traj = plan(&cfg.geometry, &cfg.placement, &home_pose(), &style);
    let end_ns = (traj.duration() * 1e9) as u64 + SETTLE_NS;
    let mut path = Vec::new();
    let mut next_record_ns = 0u64;
    let mut observations = 0;
    loop {
        let now = world.now_ns();
        if now >= next_record_ns {
            let executed = traj.sample(now as f64 * 1e-9).to_policy();
            let measured = world.proprio();
            let p = world.arm().tcp().position;
            path.push([p.x, p.y, p.z]);
            if let Some(w) = writer.as_deref_mut() {
                w.observation(&ObservationRecord {
                    stamp_ns: now,
                    points: world.point_cloud().valid().to_vec(),
                    proprio: measured,
                })?;
                w.step(&StepRecord {
                    stamp_ns: now,
                    executed,
                    a_base: None,
                    offset: None,
                    offset_gripper: None,
                    a_corr: None,
                    mask: false,
                    chunk_seq: 0,
                    index_in_chunk: 0,
                    measured: Some(measured),
                    control: None,
                })?;
            }
            observations += 1;
            while next_record_ns <= now {
                next_record_ns += ACTION_PERIOD_NS;
            }
        }
        if now >= end_ns {
            break;
        }
        let command = traj.sample((now + CONTROL_PERIOD_NS) as f64 * 1e-9);
        world.step(&command);
    }
    Ok(DemoRun {
        judgement: world.scene().judge(),
        duration_ns: world.now_ns(),
        style,
        path,
        events: *world.scene().events(),
        observations,
    })
}

/// A short stable hash of the settings that shape an episode (FNV-1a over their debug form).
pub fn config_hash(cfg: &WorldConfig) -> String {
    let text = format!("{:?}|{:?}|{:?}", cfg.geometry, cfg.camera, cfg.arm);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Record `count` successful expert demonstrations of a task at random workspace placements
/// into `dir` (`<task>-demo-<i>.mcap`). A run the expert fails is discarded (a person
/// would try again); at most `3 × count` runs are made. Returns the files.
pub fn record_demonstrations(
    geometry: TaskGeometry,
    count: usize,
    seed: u64,
    dir: &Path,
) -> Result<Vec<PathBuf>, EpisodeError> {
    record_spread_demonstrations(
        geometry,
        count,
        seed,
        Spread::Random,
        Variety::Person,
        Pace::Free,
        dir,
    )
}

/// [`record_demonstrations`] with the placements spread as `spread` says (a failed run is
/// tried again at another point of the same lattice cell), the expert's style drawn with
/// `variety` and its moves timed at `pace`.
pub fn record_spread_demonstrations(
    geometry: TaskGeometry,
    count: usize,
    seed: u64,
    spread: Spread,
    variety: Variety,
    pace: Pace,
    dir: &Path,
) -> Result<Vec<PathBuf>, EpisodeError> {
    std::fs::create_dir_all(dir).map_err(|source| EpisodeError::Io {
        path: dir.into(),
        source,
    })?;
    let mut rng = StdRng::seed_from_u64(sub_seed(seed, 3));
    let mut files = Vec::new();
    let mut attempt = 0u64;
    while files.len() < count && attempt < 3 * count as u64 {
        let placement = demo_placement(spread, files.len(), count, &mut rng);
        let episode_seed = sub_seed(seed, 100 + attempt);
        attempt += 1;
        let cfg = WorldConfig::new(geometry, placement, episode_seed);
        let name = format!("{}-demo-{:02}.mcap", geometry.kind.name(), files.len());
        let path = dir.join(&name);
        let meta = EpisodeMeta {
            task: geometry.kind.name().to_string(),
            seed: episode_seed,
            kind: EpisodeKind::Demonstration,
            outcome: None,
            policy_id: 0,
            adapter_id: 0,
            config_hash: config_hash(&cfg),
            labels: vec![format!(
                "placement={:.4},{:.4}",
                placement.xy.x, placement.xy.y
            )],
        };
        let mut writer = EpisodeWriter::create(&path, &meta)?;
        let style = Style {
            pace,
            ..drawn_style(&cfg, variety)
        };
        let run = run_expert_styled(cfg, style, Some(&mut writer))?;
        if run.judgement.success {
            writer.finish(Outcome::Success)?;
            files.push(path);
        } else {
            writer.finish(Outcome::Failure)?;
            std::fs::remove_file(&path).map_err(|source| EpisodeError::Io { path, source })?;
        }
    }
    Ok(files)
}
