//! The story the demo runs: base rollouts at a hard and an easy position, corrected rollouts
//! with the teacher nudging, the trainer training and announcing an adapter while a rollout
//! runs (inference swaps it in between two chunks, rt-loop keeps running), rollouts with the
//! adapter at both positions, then the report.
//!
//! Each rollout is its own rt-loop run against a freshly started simulator (so every episode
//! starts from the controller's home pose); inference and the trainer live across rollouts.
//! The scene and the scripted teacher are an [`EpisodeWorld`].

use super::episode_join::{EpisodeFacts, join_episode};
use super::stack::RunLayout;
use super::status::{InferenceStatus, StatusLine};
use super::supervisor::{ChildId, Supervisor};
use super::telemetry_tap::TelemetryTap;
use crate::report::{Phase, ReportInput, StoryEpisode, TelemetrySample};
use shm_types::episode::{Outcome, list_episodes};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The scene side of a rollout: places the object, follows the robot, publishes point clouds,
/// runs the teacher, judges the outcome.
pub trait EpisodeWorld {
    /// Resets the scene with the object at `xy`; the teacher nudges when `teacher` is set.
    fn begin(&mut self, xy: [f64; 2], teacher: bool, seed: u64) -> anyhow::Result<()>;
    /// Whether the task's success rule holds now.
    fn success_now(&self) -> bool;
    /// Nudge button presses of the teacher in this rollout so far.
    fn presses(&self) -> u32;
    /// Ends the rollout and judges it.
    fn end(&mut self) -> anyhow::Result<Outcome>;
}

/// One planned rollout.
#[derive(Clone, Debug)]
pub struct RolloutPlan {
    /// Where in the story.
    pub phase: Phase,
    /// Position name.
    pub position: String,
    /// Object position.
    pub xy: [f64; 2],
    /// Whether the scripted teacher nudges.
    pub teacher: bool,
}

/// Settings of the story.
#[derive(Clone, Debug)]
pub struct StorySettings {
    /// Ports, names, folders.
    pub layout: RunLayout,
    /// Policy package.
    pub policy: PathBuf,
    /// Robot host (the simulator's loopback address when simulated).
    pub robot_host: String,
    /// Whether the robot is the simulator (started per rollout).
    pub simulated: bool,
    /// rt-loop configuration.
    pub rt_config: Option<PathBuf>,
    /// Rollouts per position before the adapter.
    pub rollouts: usize,
    /// Rollouts per position with the adapter.
    pub after: usize,
    /// Corrected rollouts at the hard position.
    pub corrected: usize,
    /// Anchor rollouts to record in simulation before the story (0: none; the trainer then
    /// has only the story's own successful uncorrected rollouts as anchors).
    pub anchors: usize,
    /// Hard and easy positions.
    pub hard: [f64; 2],
    /// The easy position.
    pub easy: [f64; 2],
    /// Longest rollout.
    pub episode_s: f64,
    /// Seed.
    pub seed: u64,
    /// Redraw the status line in place.
    pub live_line: bool,
    /// Scripted teacher (false: a person at the keyboard nudges during corrected rollouts).
    pub scripted_teacher: bool,
}

/// What the story produced.
#[derive(Debug, Default)]
pub struct StoryOutcome {
    /// Report input (episodes, telemetry, log, timings).
    pub report: ReportInput,
    /// Whether an adapter reached rt-loop (a chunk with its id arrived).
    pub adapter_swapped: bool,
    /// Deadline misses within 1 s of the swap (the first chunk from the adapter).
    pub swap_deadline_misses: Option<u64>,
    /// Deadline misses during the whole rollout in which the adapter was swapped in (the
    /// trainer runs beside rt-loop for most of it).
    pub swap_rollout_deadline_misses: Option<u64>,
    /// Chunk sequence gaps in the swap rollout (a chunk rt-loop requested but never ran).
    pub swap_chunk_gaps: Option<u64>,
    /// Whether the story ran to its end (not stopped, no part missing or failed).
    pub complete: bool,
}

/// The story's plan for the settings.
pub fn plan(s: &StorySettings) -> (Vec<RolloutPlan>, Vec<RolloutPlan>) {
    let mk = |phase, position: &str, xy, teacher| RolloutPlan {
        phase,
        position: position.into(),
        xy,
        teacher,
    };
    let mut before = Vec::new();
    for _ in 0..s.rollouts {
        before.push(mk(Phase::Before, "hard", s.hard, false));
        before.push(mk(Phase::Before, "easy", s.easy, false));
    }
    for _ in 0..s.corrected {
        before.push(mk(Phase::Corrected, "hard", s.hard, true));
    }
    // A successful uncorrected rollout at the easy position is the trainer's anchor; the
    // before rollouts supply it. After the swap rollout:
    let mut after = Vec::new();
    for _ in 0..s.after {
        after.push(mk(Phase::After, "hard", s.hard, false));
        after.push(mk(Phase::After, "easy", s.easy, false));
    }
    (before, after)
}

struct Live {
    started: Instant,
    status: StatusLine,
    telemetry: Vec<TelemetrySample>,
    last_draw: Instant,
    live_line: bool,
}

impl Live {
    fn tick(
        &mut self,
        tap: &mut Option<TelemetryTap>,
        sup: &Supervisor,
        inference: Option<ChildId>,
    ) {
        if let Some(t) = tap.as_mut() {
            for s in t.drain() {
                self.telemetry.push(TelemetrySample::from_payload(&s));
                self.status.telemetry = Some(s);
            }
        }
        if self.last_draw.elapsed() < Duration::from_millis(if self.live_line { 200 } else { 1000 })
        {
            return;
        }
        self.last_draw = Instant::now();
        if let Some(id) = inference
            && let Some(s) = InferenceStatus::parse_latest(&sup.log_text(id))
        {
            self.status.inference = Some(s);
        }
        self.status.elapsed_s = self.started.elapsed().as_secs_f64();
        let line = self.status.render();
        let mut out = std::io::stdout().lock();
        if self.live_line {
            let _ = write!(out, "\r\x1b[2K{line}");
        } else {
            let _ = writeln!(out, "{line}");
        }
        let _ = out.flush();
    }

    fn say(&mut self, report: &mut ReportInput, msg: String) {
        let mut out = std::io::stdout().lock();
        if self.live_line {
            let _ = write!(out, "\r\x1b[2K");
        }
        let _ = writeln!(out, "demo: {msg}");
        report.log.push(msg);
    }
}

/// Runs the story on `world` with the processes under `sup` until done or `stop` is raised.
pub fn run_story(
    s: &StorySettings,
    sup: &mut Supervisor,
    world: &mut dyn EpisodeWorld,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<StoryOutcome> {
    let mut out = StoryOutcome::default();
    let mut live = Live {
        started: Instant::now(),
        status: StatusLine::default(),
        telemetry: Vec::new(),
        last_draw: Instant::now(),
        live_line: s.live_line,
    };
    let result = story_body(s, sup, world, stop, &mut live, &mut out);
    out.report.telemetry = std::mem::take(&mut live.telemetry);
    result.map(|()| out)
}

fn story_body(
    s: &StorySettings,
    sup: &mut Supervisor,
    world: &mut dyn EpisodeWorld,
    stop: &Arc<AtomicBool>,
    live: &mut Live,
    out: &mut StoryOutcome,
) -> anyhow::Result<()> {
    let stopped = || stop.load(Ordering::Relaxed);
    std::fs::create_dir_all(s.layout.episodes())?;
    std::fs::create_dir_all(s.layout.inference_records())?;
    if s.anchors > 0 && !record_anchors(s, sup, live, out, &stopped)? {
        return Ok(());
    }
    let t = Instant::now();
    let inference = sup.spawn(&s.layout.inference(&s.policy, s.seed))?;
    if !sup.wait_for_log(
        inference,
        "inference: ready",
        Duration::from_secs(60),
        &stopped,
    ) {
        live.say(
            &mut out.report,
            format!(
                "inference did not get ready; its log:\n{}",
                sup.log_text(inference)
            ),
        );
        return Ok(());
    }
    out.report
        .timings
        .push(("inference start".into(), t.elapsed().as_secs_f64()));
    live.say(
        &mut out.report,
        format!("inference ready with {}", s.policy.display()),
    );
    let mut tap = match TelemetryTap::open(&s.layout.prefix) {
        Ok(t) => Some(t),
        Err(e) => {
            live.say(&mut out.report, format!("no telemetry subscription: {e}"));
            None
        }
    };
    let (before, after) = plan(s);
    let mut n = 0u64;
    let t = Instant::now();
    for p in &before {
        if stopped() {
            break;
        }
        n += 1;
        if let Some(e) = rollout(
            s, sup, world, live, &mut tap, inference, &mut n, p, None, out, stop,
        )? {
            out.report.episodes.push(e);
        } else {
            return Ok(());
        }
    }
    out.report.timings.push((
        "rollouts before the adapter".into(),
        t.elapsed().as_secs_f64(),
    ));
    if stopped() {
        return Ok(());
    }
    // Train while a rollout at the easy position runs; the adapter arrives mid-rollout.
    let adapter_dir = s.layout.adapters().join("v1");
    let t = Instant::now();
    let trainer = sup.spawn(&s.layout.trainer_correct(&s.policy, &adapter_dir))?;
    live.say(
        &mut out.report,
        "trainer started: FlowCorrect adapter from the corrected rollouts".into(),
    );
    // Rollouts at the easy position while the trainer runs, until one sees the swap. A
    // successful one lasts about 10 s, so 10 of them leave the trainer well over a minute
    // even when every one succeeds (6 were once too few for 8 corrected rollouts' data).
    let mut swap_rollouts = 0;
    while !out.adapter_swapped && !stopped() && swap_rollouts < 10 {
        swap_rollouts += 1;
        n += 1;
        let p = RolloutPlan {
            phase: Phase::Swap,
            position: "easy".into(),
            xy: s.easy,
            teacher: false,
        };
        let Some(e) = rollout(
            s,
            sup,
            world,
            live,
            &mut tap,
            inference,
            &mut n,
            &p,
            Some(trainer),
            out,
            stop,
        )?
        else {
            if let Some(x) = sup.exit_of(trainer).filter(|x| !x.clean()) {
                let msg = format!(
                    "trainer failed ({}): {}",
                    x.describe(),
                    tail(&sup.log_text(trainer), 6)
                );
                live.say(&mut out.report, msg);
            }
            return Ok(());
        };
        let swapped = e.episode.chunks.iter().any(|c| c.adapter_id != 0);
        if swapped {
            out.adapter_swapped = true;
            let seqs: Vec<u64> = e.episode.chunks.iter().map(|c| c.seq).collect();
            let gaps = seqs
                .windows(2)
                .map(|w| w[1].saturating_sub(w[0]).saturating_sub(1))
                .sum();
            out.swap_chunk_gaps = Some(gaps);
            let start = e.episode.steps.first().map(|x| x.stamp_ns).unwrap_or(0);
            let end = e
                .episode
                .steps
                .last()
                .map(|x| x.stamp_ns)
                .unwrap_or(u64::MAX);
            let rollout_misses = misses_between(&live.telemetry, start, end);
            // The swap itself: from 1 s before the first adapted chunk was due to 1 s after.
            let first = e
                .episode
                .chunks
                .iter()
                .find(|c| c.adapter_id != 0)
                .map_or(start, |c| c.start_stamp_ns);
            let misses = misses_between(
                &live.telemetry,
                first.saturating_sub(SWAP_WINDOW_NS),
                first + SWAP_WINDOW_NS,
            );
            out.swap_deadline_misses = Some(misses);
            out.swap_rollout_deadline_misses = Some(rollout_misses);
            live.say(
                &mut out.report,
                format!(
                    "adapter swapped in during rollout {n}: {misses} deadline misses within 1 s of the swap \
                     ({rollout_misses} in the whole rollout, the trainer running beside it), {gaps} chunk gaps"
                ),
            );
        }
        out.report.episodes.push(e);
        if !sup.alive(trainer) && !out.adapter_swapped {
            let exit = sup
                .exit_of(trainer)
                .map(|e| e.describe())
                .unwrap_or_default();
            if !sup.log_text(trainer).is_empty() && exit.contains("exit code 0") {
                // Trained and announced after the rollout ended: the next one gets it.
                continue;
            }
            live.say(
                &mut out.report,
                format!(
                    "trainer ended without an adapter ({exit}); log tail:\n{}",
                    tail(&sup.log_text(trainer), 15)
                ),
            );
            return Ok(());
        }
    }
    out.report.timings.push((
        "adapter training and swap".into(),
        t.elapsed().as_secs_f64(),
    ));
    if !out.adapter_swapped {
        live.say(&mut out.report, "the adapter never reached rt-loop".into());
        return Ok(());
    }
    let t = Instant::now();
    for p in &after {
        if stopped() {
            return Ok(());
        }
        n += 1;
        match rollout(
            s, sup, world, live, &mut tap, inference, &mut n, p, None, out, stop,
        )? {
            Some(e) => out.report.episodes.push(e),
            None => return Ok(()),
        }
    }
    out.report.timings.push((
        "rollouts with the adapter".into(),
        t.elapsed().as_secs_f64(),
    ));
    out.complete = true;
    Ok(())
}

/// Records the anchor rollouts into the episodes folder (the trainer's data); false when that
/// failed or was stopped (the reason logged).
fn record_anchors(
    s: &StorySettings,
    sup: &mut Supervisor,
    live: &mut Live,
    out: &mut StoryOutcome,
    stopped: &dyn Fn() -> bool,
) -> anyhow::Result<bool> {
    let t = Instant::now();
    live.say(
        &mut out.report,
        format!(
            "recording {} anchor rollouts of the base policy across the grid (simulated clock)",
            s.anchors
        ),
    );
    let id = sup.spawn(&s.layout.scene_anchors(
        &s.policy,
        s.anchors,
        s.hard,
        s.seed,
        &s.layout.episodes(),
    ))?;
    while sup.wait(id, Duration::from_millis(200)).is_none() {
        if stopped() {
            return Ok(false);
        }
    }
    let log = sup.log_text(id);
    if !sup.exit_of(id).is_some_and(|e| e.clean()) {
        live.say(
            &mut out.report,
            format!("anchor rollouts failed: {}", tail(&log, 6)),
        );
        return Ok(false);
    }
    live.say(&mut out.report, tail(&log, 1));
    out.report
        .timings
        .push(("anchor rollouts".into(), t.elapsed().as_secs_f64()));
    Ok(true)
}

/// Half-width of the window around the swap in which deadline misses are counted, ns.
const SWAP_WINDOW_NS: u64 = 1_000_000_000;

/// Deadline misses rt-loop reported between the stamps `from` and `to` (ns).
fn misses_between(telemetry: &[TelemetrySample], from: u64, to: u64) -> u64 {
    let mut inside = telemetry
        .iter()
        .filter(|t| t.stamp_ns >= from && t.stamp_ns <= to);
    match (inside.next(), inside.next_back()) {
        (Some(a), Some(b)) => b.deadline_misses.saturating_sub(a.deadline_misses),
        _ => 0,
    }
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Tries of one rollout when rt-loop stopped by itself.
const ROLLOUT_TRIES: u32 = 3;

/// Runs the rollout planned as `p` as episode `*next`. When rt-loop stops the robot by itself
/// (stale robot state after a stall of the machine, a protective stop) the rollout is repeated
/// as the next episode number, up to [`ROLLOUT_TRIES`] tries, the stopped try's recording kept
/// aside in `episodes/stopped/`. `None` when the story cannot go on (the reason said).
#[allow(clippy::too_many_arguments)]
fn rollout(
    s: &StorySettings,
    sup: &mut Supervisor,
    world: &mut dyn EpisodeWorld,
    live: &mut Live,
    tap: &mut Option<TelemetryTap>,
    inference: ChildId,
    next: &mut u64,
    p: &RolloutPlan,
    trainer: Option<ChildId>,
    out: &mut StoryOutcome,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<Option<StoryEpisode>> {
    let stopped = || stop.load(Ordering::Relaxed);
    for attempt in 1..=ROLLOUT_TRIES {
        let n = *next;
        // Whether a stopped try is followed by another (it takes the next episode number).
        let mut retry = |live: &mut Live, out: &mut StoryOutcome| {
            if attempt >= ROLLOUT_TRIES || stopped() {
                return false;
            }
            live.say(
                &mut out.report,
                format!(
                    "rollout {n} is repeated (try {} of {ROLLOUT_TRIES})",
                    attempt + 1
                ),
            );
            *next = n + 1;
            true
        };
        let name = format!("{n:02}-{}-{}", p.phase.name(), p.position);
        live.status.phase = format!("{} {} #{n}", p.phase.name(), p.position);
        let sim = if s.simulated {
            let id = sup.spawn(&s.layout.ur_sim())?;
            if !sup.wait_for_log(id, "ur-sim: rtde", Duration::from_secs(10), &stopped) {
                live.say(
                    &mut out.report,
                    format!("simulator did not start: {}", tail(&sup.log_text(id), 10)),
                );
                return Ok(None);
            }
            Some(id)
        } else {
            None
        };
        world.begin(p.xy, p.teacher && s.scripted_teacher, s.seed + n)?;
        let rt =
            sup.spawn(
                &s.layout
                    .rt_loop(n, &s.robot_host, s.simulated, s.rt_config.as_deref()),
            )?;
        let started = Instant::now();
        let mut success_since: Option<Instant> = None;
        let mut died = false;
        while !stopped() {
            live.tick(tap, sup, Some(inference));
            if !sup.alive(rt) {
                died = true;
                break;
            }
            if !sup.alive(inference) {
                live.say(
                    &mut out.report,
                    format!("inference ended: {}", tail(&sup.log_text(inference), 10)),
                );
                break;
            }
            if let Some(t) = trainer
                && !sup.alive(t)
                && let Some(e) = sup.exit_of(t)
                && !e.clean()
            {
                break;
            }
            if world.success_now() {
                let since = *success_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_millis(1500) {
                    break;
                }
            }
            if started.elapsed().as_secs_f64() > s.episode_s {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        // rt-loop first: it brings the robot to rest and finishes its recording.
        let rt_exit = sup.stop(rt, Duration::from_secs(5));
        if let Some(id) = sim {
            sup.stop(id, Duration::from_secs(3));
        }
        let outcome = world.end()?;
        let presses = world.presses();
        live.tick(tap, sup, Some(inference));
        if died {
            live.say(
                &mut out.report,
                format!(
                    "rt-loop of rollout {n} ended by itself ({}); log tail:\n{}",
                    rt_exit.map(|e| e.describe()).unwrap_or_default(),
                    tail(&sup.log_text(rt), 12)
                ),
            );
        }
        let outcome = if stopped() { Outcome::Aborted } else { outcome };
        let letter = match outcome {
            Outcome::Success => 'S',
            Outcome::Failure => 'F',
            Outcome::Aborted => 'A',
        };
        live.status.outcomes.push(letter);
        let rt_files = list_episodes(&s.layout.rt_records(n)).unwrap_or_default();
        let Some(rt_file) = rt_files.last() else {
            live.say(
                &mut out.report,
                format!("rollout {n}: rt-loop recorded nothing"),
            );
            if died && retry(live, out) {
                continue;
            }
            return Ok(None);
        };
        let inf_file = find_inference_record(&s.layout.inference_records(), n);
        let facts = EpisodeFacts {
            task: s.layout.task.clone(),
            seed: s.seed + n,
            outcome,
            labels: vec![
                format!("phase:{}", p.phase.name()),
                format!("position:{}", p.position),
                format!("rollout:{n}"),
            ],
            config_hash: String::new(),
        };
        // A stopped try is kept, but out of the trainer's data and the story's episodes.
        let folder = if died {
            s.layout.episodes().join("stopped")
        } else {
            s.layout.episodes()
        };
        std::fs::create_dir_all(&folder)?;
        let joined = folder.join(format!("{name}.mcap"));
        let episode = join_episode(rt_file, inf_file.as_deref(), &facts, &joined)?;
        live.say(
            &mut out.report,
            format!(
                "rollout {name}: {outcome:?} after {:.1} s, {} steps, {} chunks, {} corrected steps, {presses} teacher presses",
                started.elapsed().as_secs_f64(),
                episode.steps.len(),
                episode.chunks.len(),
                episode.steps.iter().filter(|x| x.mask).count()
            ),
        );
        if died {
            if retry(live, out) {
                continue;
            }
            return Ok(None);
        }
        return Ok(Some(StoryEpisode {
            name,
            phase: p.phase,
            position: p.position.clone(),
            episode,
        }));
    }
    Ok(None)
}

/// Inference's record of episode `n` (`inference-<n>.mcap`, or a name starting so).
pub fn find_inference_record(dir: &Path, n: u64) -> Option<PathBuf> {
    let exact = dir.join(format!("inference-{n}.mcap"));
    if exact.exists() {
        return Some(exact);
    }
    let prefix = format!("inference-{n}-");
    list_episodes(dir).ok()?.into_iter().find(|p| {
        p.file_name()
            .is_some_and(|f| f.to_string_lossy().starts_with(&prefix))
    })
}
