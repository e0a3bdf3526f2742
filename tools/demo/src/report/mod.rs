//! The demo's report folder: success before and after the adapter, executed versus corrected
//! trajectories, the gate's activity over time and the control-loop jitter histogram as PNG
//! pictures ([`figures`]), a Markdown summary ([`summary`]), and the recordings.

pub mod figures;
pub mod path;
pub mod summary;

use rt_loop::command_stats::CommandStats;
use shm_types::episode::{Episode, Outcome};
use std::path::{Path, PathBuf};

/// Where in the story an episode ran.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Phase {
    /// Base policy, before any correction.
    Before,
    /// Base policy with the teacher nudging.
    Corrected,
    /// Base policy while the trainer trains beside the live stack.
    Training,
    /// The rollout during which the adapter was swapped in.
    Swap,
    /// With the adapter.
    After,
}

impl Phase {
    /// Name used in labels and tables.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Before => "before",
            Phase::Corrected => "corrected",
            Phase::Training => "training",
            Phase::Swap => "swap",
            Phase::After => "after",
        }
    }
}

/// One episode of the story.
#[derive(Clone, Debug)]
pub struct StoryEpisode {
    /// Short name (`before-hard-1`, …).
    pub name: String,
    /// Where in the story it ran.
    pub phase: Phase,
    /// Position name (`hard`, `easy`).
    pub position: String,
    /// The joined episode.
    pub episode: Episode,
}

impl StoryEpisode {
    /// Whether the scene judged it a success.
    pub fn success(&self) -> bool {
        self.episode.meta.outcome == Some(Outcome::Success)
    }

    /// Steps with an active correction.
    pub fn corrected_steps(&self) -> usize {
        self.episode.steps.iter().filter(|s| s.mask).count()
    }

    /// The 125 Hz cycles behind the recorded steps: cycles, cycles the envelope clamped,
    /// the command's largest distance from the corrected target. `None` when the recording
    /// carries no per-step control figures.
    pub fn control(&self) -> Option<CommandStats> {
        self.control_after(0)
    }

    /// [`Self::control`] over the steps stamped at least `opening_ns` after the rollout's
    /// first step (the opening move left out); `None` when no such step carries figures.
    pub fn control_after(&self, opening_ns: u64) -> Option<CommandStats> {
        let start = self.episode.steps.first()?.stamp_ns;
        let mut all = CommandStats::default();
        let mut any = false;
        for c in self
            .episode
            .steps
            .iter()
            .filter(|s| s.stamp_ns >= start.saturating_add(opening_ns))
            .filter_map(|s| s.control.as_ref())
        {
            any = true;
            all.absorb_step(c);
        }
        any.then_some(all)
    }

    /// The command against the way the corrected target went, timing aside ([`path`]).
    pub fn path_following(&self) -> Option<path::PathFollowing> {
        path::path_following(
            &self.episode.steps,
            shm_types::dims::ACTION_PERIOD_NS as f64 * 1e-9,
        )
    }
}

/// One telemetry sample from rt-loop, as the demo saw it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TelemetrySample {
    /// Monotonic time, ns (the same clock as the episode stamps).
    pub stamp_ns: u64,
    /// Wake-up latency p99 of the window, µs.
    pub wake_p99_us: f64,
    /// Wake-up latency max of the window, µs.
    pub wake_max_us: f64,
    /// Cycle compute time p99 of the window, µs.
    pub compute_p99_us: f64,
    /// Deadline misses since rt-loop started.
    pub deadline_misses: u64,
    /// Cycles since rt-loop started (a new rt-loop run starts again from 0).
    pub cycles: u64,
    /// Wake-up latency p99 over every cycle since rt-loop started, µs.
    pub wake_run_p99_us: f64,
    /// Chunks received since rt-loop started.
    pub chunks_received: u64,
    /// Whether the gate chose the adapted head.
    pub gate_open: bool,
    /// Adapter of the chunk being executed.
    pub adapter_id: u64,
    /// |b| translation, m.
    pub offset_m: f64,
    /// Nudge button held.
    pub nudge: bool,
}

impl TelemetrySample {
    /// From an rt-loop telemetry payload.
    pub fn from_payload(t: &shm_types::rt_to_tools::Telemetry) -> Self {
        Self {
            stamp_ns: t.header.stamp_ns,
            wake_p99_us: t.wake_latency_p99_ns as f64 / 1e3,
            wake_max_us: t.wake_latency_max_ns as f64 / 1e3,
            compute_p99_us: t.compute_p99_ns as f64 / 1e3,
            deadline_misses: t.deadline_misses,
            cycles: t.cycles,
            wake_run_p99_us: t.wake_latency_run_p99_ns as f64 / 1e3,
            chunks_received: t.chunks_received,
            gate_open: t.gate_open != 0,
            adapter_id: t.adapter_id,
            offset_m: t.offset_translation_m as f64,
            nudge: t.nudge_active != 0,
        }
    }
}

/// Everything the report is made from.
#[derive(Clone, Debug, Default)]
pub struct ReportInput {
    /// Title line.
    pub title: String,
    /// Episodes in story order.
    pub episodes: Vec<StoryEpisode>,
    /// Telemetry over the whole run.
    pub telemetry: Vec<TelemetrySample>,
    /// What ran and what did not, in order (one line each).
    pub log: Vec<String>,
    /// Wall time of each stage, s.
    pub timings: Vec<(String, f64)>,
    /// How each process ended.
    pub exits: Vec<String>,
    /// Folder holding the recordings (relative to the report folder when inside it).
    pub recordings: Option<PathBuf>,
    /// `cyclictest` run beside the story (or why it did not run); `None` when not tried.
    pub cyclictest: Option<Result<rt_loop::cyclictest::LatencySummary, String>>,
}

impl ReportInput {
    /// Appends what a later stage produced (the story's episodes, telemetry, log, timings,
    /// exits, reference latency) to this input, keeping this one's title and recordings
    /// folder unless it has none. Every field is named, so a new one cannot be dropped here.
    pub fn absorb(&mut self, later: ReportInput) {
        let ReportInput {
            title,
            mut episodes,
            mut telemetry,
            mut log,
            mut timings,
            mut exits,
            recordings,
            cyclictest,
        } = later;
        if self.title.is_empty() {
            self.title = title;
        }
        self.episodes.append(&mut episodes);
        self.telemetry.append(&mut telemetry);
        self.log.append(&mut log);
        self.timings.append(&mut timings);
        self.exits.append(&mut exits);
        self.recordings = self.recordings.take().or(recordings);
        self.cyclictest = cyclictest.or(self.cyclictest.take());
    }

    /// rt-loop's whole-run wake-up p99 of each of its runs (one a rollout), µs: the last
    /// telemetry sample before the cycle counter starts again.
    pub fn run_wake_p99s(&self) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, t) in self.telemetry.iter().enumerate() {
            let next = self.telemetry.get(i + 1);
            if next.is_none_or(|n| n.cycles < t.cycles) {
                out.push(t.wake_run_p99_us);
            }
        }
        out
    }
}

/// Success counts of a phase at a position: (successes, episodes).
pub fn success_of(input: &ReportInput, phase: Phase, position: &str) -> (usize, usize) {
    let eps: Vec<&StoryEpisode> = input
        .episodes
        .iter()
        .filter(|e| e.phase == phase && e.position == position)
        .collect();
    (eps.iter().filter(|e| e.success()).count(), eps.len())
}

/// Positions in order of first appearance.
pub fn positions(input: &ReportInput) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for e in &input.episodes {
        if !v.contains(&e.position) {
            v.push(e.position.clone());
        }
    }
    v
}

/// Files the report wrote.
#[derive(Clone, Debug, Default)]
pub struct ReportFiles {
    /// The Markdown summary.
    pub summary: PathBuf,
    /// The pictures written.
    pub figures: Vec<PathBuf>,
    /// Pictures that could not be drawn, with the reason.
    pub figure_errors: Vec<String>,
}

/// Writes the report into `dir` (created): the pictures, then `summary.md`.
pub fn write_report(dir: &Path, input: &ReportInput) -> anyhow::Result<ReportFiles> {
    std::fs::create_dir_all(dir)?;
    let mut files = ReportFiles::default();
    let jobs: [(&str, figures::Figure); 4] = [
        ("success.png", figures::success_before_after),
        ("trajectories.png", figures::trajectories),
        ("gate.png", figures::gate_activity),
        ("jitter.png", figures::jitter_histogram),
    ];
    for (name, draw) in jobs {
        let path = dir.join(name);
        match draw(&path, input) {
            Ok(()) => files.figures.push(path),
            Err(e) => files.figure_errors.push(format!("{name}: {e}")),
        }
    }
    let md = summary::markdown(input, &files);
    files.summary = dir.join("summary.md");
    std::fs::write(&files.summary, md)?;
    Ok(files)
}

#[cfg(test)]
mod tests;
