//! The story the demo runs: base rollouts at a hard and an easy position, corrected rollouts
//! with the teacher nudging, the trainer training beside live rollouts at the easy position
//! ([`training`]), the adapter announced a few seconds into the next rollout (inference swaps
//! it in between two chunks, rt-loop keeps running), rollouts with the adapter at both
//! positions, then the report.
//!
//! The order is fixed by design, not by a race: the trainer's own progress file says when it
//! is done (and when it is too late), and the announcement waits for a running rollout, so the
//! swap always happens inside one.
//!
//! Each rollout is its own rt-loop run against a freshly started simulator (so every episode
//! starts from the controller's home pose); inference and the trainer live across rollouts
//! ([`rollout`]). The scene and the scripted teacher are an [`EpisodeWorld`].

mod anchors;
mod live;
mod rollout;
mod start;
pub mod training;
mod tries;

use super::host_stall::Stalls;
use super::reference_latency::ReferenceLatency;
use super::stack::RunLayout;
use super::story_file::{LATE_START_US, StoryFacts};
use super::supervisor::{ChildId, Supervisor};
use super::telemetry_tap::TelemetryTap;
use crate::report::{Phase, ReportInput, TelemetrySample};
use anchors::record_anchors;
use live::Live;
use rollout::During;
pub use rollout::find_inference_record;
use shm_types::bus::AdapterAnnouncer;
use shm_types::episode::Outcome;
use shm_types::trainer_progress::WrittenAdapter;
use start::begin;
pub use start::run_rollouts;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use training::{Training, TrainingState};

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
    /// The scene's seed (camera noise, the teacher); `None`: the story's seed + the episode
    /// number.
    pub seed: Option<u64>,
}

/// Settings of the story.
#[derive(Clone, Debug)]
pub struct StorySettings {
    /// Ports, names, folders.
    pub layout: RunLayout,
    /// Policy package.
    pub policy: PathBuf,
    /// An adapter package inference serves from its start (`None`: the base policy until
    /// the story's own adapter is swapped in).
    pub adapter: Option<PathBuf>,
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
    /// What `story.json` states about the run.
    pub facts: StoryFacts,
}

/// The story's plan for the settings: the rollouts before the corrected ones, and those after
/// the swap.
pub fn plan(s: &StorySettings) -> (Vec<RolloutPlan>, Vec<RolloutPlan>) {
    let mk = |phase, position: &str, xy, teacher| RolloutPlan {
        phase,
        position: position.into(),
        xy,
        teacher,
        seed: None,
    };
    let mut before = Vec::new();
    for _ in 0..s.rollouts {
        before.push(mk(Phase::Before, "hard", s.hard, false));
        before.push(mk(Phase::Before, "easy", s.easy, false));
    }
    // A successful uncorrected rollout at the easy position is the trainer's anchor; the
    // before rollouts supply it. The corrected rollouts follow them ([`Story::corrected`]);
    // after the training and the swap rollout:
    let mut after = Vec::new();
    for _ in 0..s.after {
        after.push(mk(Phase::After, "hard", s.hard, false));
        after.push(mk(Phase::After, "easy", s.easy, false));
    }
    (before, after)
}

/// Runs the story on `world` with the processes under `sup` until done or `stop` is raised.
pub fn run_story(
    s: &StorySettings,
    sup: &mut Supervisor,
    world: &mut dyn EpisodeWorld,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<StoryOutcome> {
    let mut out = StoryOutcome::default();
    let mut live = Live::new(s.live_line);
    // The reference beside the whole story (an hour at most; stopped when the story ends).
    let reference = ReferenceLatency::start(3600);
    let result = story_body(s, sup, world, stop, &mut live, &mut out);
    let reference = reference.finish();
    out.facts.cyclictest_max_us = reference.as_ref().ok().map(|r| r.max_us);
    out.report.cyclictest = Some(reference);
    out.report.telemetry = std::mem::take(&mut live.telemetry);
    let lines = crate::report::summary::control_lines(&out.report);
    out.report.log.extend(lines);
    out.report.log.push(out.facts.stopped_tries_line());
    result.map(|()| out)
}

/// Everything a rollout works with.
struct Story<'a> {
    s: &'a StorySettings,
    sup: &'a mut Supervisor,
    world: &'a mut dyn EpisodeWorld,
    live: &'a mut Live,
    tap: TelemetryTap,
    inference: ChildId,
    /// The demo's own publisher on the `adapter` service, open from the story's start.
    announcer: AdapterAnnouncer,
    out: &'a mut StoryOutcome,
    stop: &'a AtomicBool,
    /// Number of the next episode.
    next: u64,
    /// Whether the machine holds real-time threads off (evidence for a stopped try).
    stalls: Stalls,
}

impl Story<'_> {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn say(&mut self, msg: String) {
        self.live.say(&mut self.out.report, msg);
    }

    /// The story cannot go on: says why and keeps it for `story.json`.
    fn fail(&mut self, why: String) {
        self.say(why.clone());
        self.out.facts.failure.get_or_insert(why);
    }

    /// Runs the planned rollouts in order; false when the story cannot go on.
    fn rollouts(&mut self, plans: &[RolloutPlan]) -> anyhow::Result<bool> {
        for p in plans {
            if self.stopped() {
                return Ok(false);
            }
            match self.rollout(p, &mut During::default())? {
                Some(e) => self.out.report.episodes.push(e),
                None => return Ok(false),
            }
        }
        Ok(!self.stopped())
    }

    /// The corrected rollouts at the hard position: `corrected` of them with at least one
    /// corrected step. One in which the teacher saw nothing to correct (the base policy was on
    /// its way) does not count and another follows, up to twice the number asked for in all.
    /// False when the story cannot go on.
    fn corrected(&mut self) -> anyhow::Result<bool> {
        let p = RolloutPlan {
            phase: Phase::Corrected,
            position: "hard".into(),
            xy: self.s.hard,
            teacher: true,
            seed: None,
        };
        let want = self.s.corrected;
        let (mut with, mut tries) = (0, 0);
        while with < want {
            if tries >= 2 * want {
                self.fail(format!(
                    "only {with} of {tries} corrected rollouts had a corrected step ({want} asked for)"
                ));
                return Ok(false);
            }
            if self.stopped() {
                return Ok(false);
            }
            tries += 1;
            let Some(e) = self.rollout(&p, &mut During::default())? else {
                return Ok(false);
            };
            if e.corrected_steps() > 0 {
                with += 1;
            } else {
                self.say(format!(
                    "rollout {}: no corrected step (the teacher saw nothing to correct); it does not count",
                    e.name
                ));
            }
            self.out.report.episodes.push(e);
        }
        Ok(!self.stopped())
    }

    /// Trains the adapter beside live rollouts at the easy position; the package once the
    /// trainer is done, `None` when the story cannot go on (the reason said).
    fn train(&mut self) -> anyhow::Result<Option<WrittenAdapter>> {
        let adapter_dir = self.s.layout.adapters().join("v1");
        let progress = self.s.layout.trainer_progress();
        std::fs::remove_file(&progress).ok();
        // The base policy's own successes at the hard position are no anchors: they would ask
        // the adapter to keep there what the corrections change (one such anchor took a live
        // adapter from 34/50 to 8/50 at that position on the simulated clock).
        let id = self.sup.spawn(&self.s.layout.trainer_correct(
            &self.s.policy,
            &adapter_dir,
            &rollout::position_label("hard"),
        ))?;
        self.say(format!(
            "trainer started (nice {}): FlowCorrect adapter from the corrected rollouts; \
             rollouts at the easy position go on beside it",
            super::stack::TRAINER_NICE
        ));
        let mut training = Training::new(id, progress);
        let done = loop {
            match training.poll(self.sup) {
                TrainingState::Running => {}
                TrainingState::Done(a) => break Some(a),
                TrainingState::Failed(why) => {
                    self.fail(why);
                    break None;
                }
            }
            for l in training.take_lines() {
                self.say(l);
            }
            if self.stopped() {
                break None;
            }
            let p = RolloutPlan {
                phase: Phase::Training,
                position: "easy".into(),
                xy: self.s.easy,
                teacher: false,
                seed: None,
            };
            let mut during = During::beside(&mut training);
            let Some(e) = self.rollout(&p, &mut during)? else {
                break None;
            };
            self.out.report.episodes.push(e);
            self.out.facts.training_rollouts += 1;
        };
        for l in training.take_lines() {
            self.say(l);
        }
        self.out.facts.trainer = training.last().cloned();
        self.live.status.trainer = None;
        self.out
            .report
            .timings
            .push(("adapter training".into(), training.elapsed_s()));
        if done.is_none() && self.sup.alive(id) {
            self.sup.stop(id, Duration::from_secs(3));
        }
        self.out.facts.adapter.clone_from(&done);
        Ok(done)
    }

    /// The swap rollout at the easy position: the adapter is announced once it runs on base
    /// chunks, and the rollout lasts until rt-loop has run adapted chunks for a while. False
    /// when the story cannot go on.
    fn swap(&mut self, adapter: &WrittenAdapter) -> anyhow::Result<bool> {
        let p = RolloutPlan {
            phase: Phase::Swap,
            position: "easy".into(),
            xy: self.s.easy,
            teacher: false,
            seed: None,
        };
        let mut during = During::announcing(adapter.clone());
        let Some(e) = self.rollout(&p, &mut during)? else {
            return Ok(false);
        };
        let Some(announced) = during.announced_at_s else {
            self.out.report.episodes.push(e);
            self.fail("the swap rollout ended before the adapter could be announced".into());
            return Ok(false);
        };
        self.out.facts.announced_at_s = Some(announced);
        let Some(first) = e.episode.chunks.iter().find(|c| c.adapter_id != 0) else {
            let why = format!(
                "the adapter announced {announced:.1} s into rollout {} never reached rt-loop; inference's log tail:\n{}",
                e.name,
                tail(&self.sup.log_text(self.inference), 8)
            );
            self.out.report.episodes.push(e);
            self.fail(why);
            return Ok(false);
        };
        self.out.facts.adapter_swapped = true;
        self.out.facts.announce_to_adapted_s = during.adapted_after_s;
        let gaps = e
            .episode
            .chunks
            .windows(2)
            .map(|w| w[1].seq.saturating_sub(w[0].seq).saturating_sub(1))
            .sum();
        let start = e.episode.steps.first().map_or(0, |x| x.stamp_ns);
        let end = e.episode.steps.last().map_or(u64::MAX, |x| x.stamp_ns);
        let (rollout_misses, _) = misses_between(&self.live.telemetry, start, end);
        // The swap itself: from 1 s before the first adapted chunk was due to 1 s after.
        let at = first.start_stamp_ns;
        let (misses, late) = misses_between(
            &self.live.telemetry,
            at.saturating_sub(SWAP_WINDOW_NS),
            at + SWAP_WINDOW_NS,
        );
        self.out.facts.swap_chunk_gaps = Some(gaps);
        self.out.facts.swap_deadline_misses = Some(misses);
        self.out.facts.swap_late_start_misses = Some(late);
        self.out.facts.swap_rollout_deadline_misses = Some(rollout_misses);
        self.out.facts.swap_episode = Some(e.name.clone());
        let msg = format!(
            "adapter swapped in during rollout {}: announced {announced:.1} s in, first adapted chunk {} \
             (chunk seq {}), {misses} deadline misses within 1 s of the swap ({late} of them where the \
             loop woke more than half a period late; {rollout_misses} in the whole rollout), {gaps} \
             chunk gaps",
            e.name,
            during
                .adapted_after_s
                .map(|s| format!("{s:.2} s after the announcement"))
                .unwrap_or_else(|| "seen in the record".into()),
            first.seq,
        );
        self.say(msg);
        self.out.report.episodes.push(e);
        Ok(true)
    }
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
    let Some(mut story) = begin(s, sup, world, stop, live, out)? else {
        return Ok(());
    };
    let (before, after) = plan(s);
    let t = Instant::now();
    if !story.rollouts(&before)? || !story.corrected()? {
        return Ok(());
    }
    story.out.report.timings.push((
        "rollouts before the adapter".into(),
        t.elapsed().as_secs_f64(),
    ));
    let Some(adapter) = story.train()? else {
        return Ok(());
    };
    let t = Instant::now();
    if !story.swap(&adapter)? {
        return Ok(());
    }
    story
        .out
        .report
        .timings
        .push(("swap rollout".into(), t.elapsed().as_secs_f64()));
    let t = Instant::now();
    if !story.rollouts(&after)? {
        return Ok(());
    }
    story.out.report.timings.push((
        "rollouts with the adapter".into(),
        t.elapsed().as_secs_f64(),
    ));
    story.out.facts.complete = true;
    Ok(())
}

/// Half-width of the window around the swap in which deadline misses are counted, ns.
const SWAP_WINDOW_NS: u64 = 1_000_000_000;

/// Deadline misses rt-loop reported between the stamps `from` and `to` (ns): all of them,
/// and those in telemetry windows whose latest wake-up came later than [`LATE_START_US`] (the
/// SCHED_FIFO loop held off; the live story test takes them for the host's when `cyclictest`
/// beside the story was held off that long too). A miss in a window that woke on time is the
/// loop's own work.
fn misses_between(telemetry: &[TelemetrySample], from: u64, to: u64) -> (u64, u64) {
    let mut misses = (0, 0);
    for w in telemetry.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a.stamp_ns < from || b.stamp_ns > to {
            continue;
        }
        let n = b.deadline_misses.saturating_sub(a.deadline_misses);
        misses.0 += n;
        if b.wake_max_us > LATE_START_US {
            misses.1 += n;
        }
    }
    misses
}

/// The last `n` lines of `s`.
fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::{TelemetrySample, misses_between};

    fn at(stamp_ns: u64, deadline_misses: u64, wake_max_us: f64) -> TelemetrySample {
        TelemetrySample {
            stamp_ns,
            deadline_misses,
            wake_max_us,
            ..TelemetrySample::default()
        }
    }

    #[test]
    fn misses_in_windows_that_woke_half_a_period_late_are_told_apart() {
        let t = [
            at(0, 0, 50.0),
            at(100, 2, 50.0),    // 2 misses, woke on time: the loop's
            at(200, 5, 9_000.0), // 3 misses, woke 9 ms late: the host's
            at(300, 5, 50.0),
            at(400, 9, 50.0), // outside the interval asked
        ];
        assert_eq!(misses_between(&t, 0, 300), (5, 3));
        assert_eq!(misses_between(&t, 150, 300), (0, 0));
        assert_eq!(misses_between(&t, 100, 200), (3, 3));
    }
}
