//! `report/story.json`: what the story did, for scripts and the integration test. One serde
//! type, written by the demo and read by whoever checks a run.

use super::story::StoryOutcome;
use serde::{Deserialize, Serialize};
use shm_types::trainer_progress::{TrainerProgress, WrittenAdapter};
use std::path::Path;

/// A wake-up later than this, µs (half of rt-loop's 8 ms period), is a late start: the
/// SCHED_FIFO thread was held off, rt-loop's in a telemetry window
/// ([`StoryFacts::swap_late_start_misses`]) or cyclictest's beside the story
/// ([`StoryFacts::cyclictest_max_us`]).
pub const LATE_START_US: f64 = shm_types::dims::CONTROL_PERIOD_NS as f64 * 1e-3 / 2.0;

/// One episode of the story.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoryFileEpisode {
    /// Short name (`03-corrected-hard`).
    pub name: String,
    /// Phase of the story (`before`, `corrected`, `training`, `swap`, `after`).
    pub phase: String,
    /// Position name (`hard`, `easy`).
    pub position: String,
    /// Outcome the scene judged (`Success`, `Failure`, `Aborted`).
    pub outcome: Option<String>,
    /// Steps recorded with the nudge active.
    pub corrected_steps: usize,
}

/// A try of a rollout that rt-loop stopped by itself (stale robot state, a lost chunk
/// source, a protective stop); the rollout was repeated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoppedTry {
    /// Its episode number (the recording is in `episodes/stopped/`).
    pub episode: u64,
    /// The latest wake-up of the demo's SCHED_FIFO meter in the seconds before the stop, ms
    /// (`None` when the meter could not run): the machine held real-time threads off.
    pub host_stall_ms: Option<f64>,
    /// Whether it was taken for the machine's (a stall beyond
    /// [`HOST_STALL_MS`]) and so did not count against the rollout's tries.
    pub host_caused: bool,
}

/// A SCHED_FIFO thread held off longer than this, ms (one control period), is a stall of the
/// machine: no controller holds a real-time thread off for a whole period.
pub const HOST_STALL_MS: f64 = shm_types::dims::CONTROL_PERIOD_NS as f64 * 1e-6;

/// What the story states about its run: the part of `story.json` the story itself fills in.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StoryFacts {
    /// Whether the story ran to its end (not stopped, no part missing or failed).
    pub complete: bool,
    /// Why it did not, when it did not (and was not stopped by the user).
    pub failure: Option<String>,
    /// Whether rt-loop ran a chunk of the adapter.
    pub adapter_swapped: bool,
    /// The rollout in which the adapter was swapped in.
    pub swap_episode: Option<String>,
    /// Seconds into the swap rollout at which the adapter was announced.
    pub announced_at_s: Option<f64>,
    /// Seconds from the announcement to the first adapted chunk rt-loop ran.
    pub announce_to_adapted_s: Option<f64>,
    /// Deadline misses from 1 s before to 1 s after the first adapted chunk.
    pub swap_deadline_misses: Option<u64>,
    /// Of those, the misses in telemetry windows whose latest wake-up came later than
    /// [`LATE_START_US`]: the loop held off, not its own work running long.
    pub swap_late_start_misses: Option<u64>,
    /// The latest wake-up of `cyclictest` run beside the whole story, µs (none when it could
    /// not run): whether the host held SCHED_FIFO threads off while the story ran.
    pub cyclictest_max_us: Option<f64>,
    /// Every try of a rollout that rt-loop stopped by itself, in story order.
    #[serde(default)]
    pub stopped_tries: Vec<StoppedTry>,
    /// Deadline misses in the whole swap rollout.
    pub swap_rollout_deadline_misses: Option<u64>,
    /// Chunk sequence gaps in the swap rollout (a chunk rt-loop requested but never ran).
    pub swap_chunk_gaps: Option<u64>,
    /// Rollouts run while the trainer trained.
    pub training_rollouts: usize,
    /// The trainer's last progress report.
    pub trainer: Option<TrainerProgress>,
    /// The adapter package it wrote.
    pub adapter: Option<WrittenAdapter>,
}

impl StoryFacts {
    /// The report's line on the tries rt-loop stopped by itself.
    pub fn stopped_tries_line(&self) -> String {
        let tries = &self.stopped_tries;
        let host = tries.iter().filter(|t| t.host_caused).count();
        format!(
            "rt-loop stopped by itself in {} tries (stale robot state, a lost chunk source, a protective stop), {host} of them just after the machine held real-time threads off beyond a control period; each such rollout was repeated",
            tries.len()
        )
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoryFile {
    /// What the story states about its run.
    #[serde(flatten)]
    pub facts: StoryFacts,
    /// Stopped by the user (Ctrl-C).
    pub interrupted: bool,
    /// Every episode, in story order.
    pub episodes: Vec<StoryFileEpisode>,
    /// Wall time of the whole demo, s.
    pub wall_s: f64,
}

impl StoryFile {
    /// The file for a story's outcome.
    pub fn of(outcome: &StoryOutcome, interrupted: bool, wall_s: f64) -> Self {
        Self {
            facts: outcome.facts.clone(),
            interrupted,
            episodes: outcome
                .report
                .episodes
                .iter()
                .map(|e| StoryFileEpisode {
                    name: e.name.clone(),
                    phase: e.phase.name().into(),
                    position: e.position.clone(),
                    outcome: e.episode.meta.outcome.map(|o| format!("{o:?}")),
                    corrected_steps: e.corrected_steps(),
                })
                .collect(),
            wall_s,
        }
    }

    /// Writes it as pretty JSON.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let json = serde_json::to_string_pretty(self)?;
        std::fs::write(path, json).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// Reads one.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}
