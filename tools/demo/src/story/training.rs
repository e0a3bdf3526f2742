//! The trainer beside the live stack, watched through its progress file: how far it is, when
//! it has to be done by, and what it wrote.
//!
//! The deadline comes from the trainer's own pace, not from a count of rollouts: once a tenth
//! of its epochs are done, it must finish within [`PACE_MARGIN`] × the time its pace so far
//! predicts, plus [`DEADLINE_SLACK`]; before that, within [`STALL_LIMIT`] of its last report.

use super::super::supervisor::{ChildId, Supervisor};
use shm_types::trainer_progress::{TrainerProgress, TrainingStage, WrittenAdapter};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How far over its own predicted finish the trainer may run.
pub const PACE_MARGIN: f64 = 3.0;
/// Added to the predicted finish (a VM stall, writing the package).
pub const DEADLINE_SLACK: Duration = Duration::from_secs(60);
/// Longest time without a new progress report (loading and conditioning the samples report
/// only at their end).
pub const STALL_LIMIT: Duration = Duration::from_secs(180);
/// How often the story says how far the trainer is.
const SAY_EVERY: Duration = Duration::from_secs(10);

/// Where the training is, as the story sees it.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainingState {
    /// Still running.
    Running,
    /// The trainer exited cleanly after writing this package.
    Done(WrittenAdapter),
    /// The training cannot be waited on any more: why.
    Failed(String),
}

/// The running trainer.
pub struct Training {
    id: ChildId,
    progress: PathBuf,
    started: Instant,
    last: Option<TrainerProgress>,
    last_change: Instant,
    deadline: Option<Instant>,
    last_said: Option<Instant>,
    /// The state once the training is over.
    finished: Option<TrainingState>,
    /// Lines the story should say (progress, deadline), taken by [`Self::take_lines`].
    lines: Vec<String>,
}

impl Training {
    /// Watches the trainer `id` writing its progress to `progress`.
    pub fn new(id: ChildId, progress: PathBuf) -> Self {
        let now = Instant::now();
        Self {
            id,
            progress,
            started: now,
            last: None,
            last_change: now,
            deadline: None,
            last_said: None,
            finished: None,
            lines: Vec::new(),
        }
    }

    /// The trainer's process.
    pub fn id(&self) -> ChildId {
        self.id
    }

    /// The newest progress report.
    pub fn last(&self) -> Option<&TrainerProgress> {
        self.last.as_ref()
    }

    /// Seconds since the trainer was started.
    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Lines to say since the last call.
    pub fn take_lines(&mut self) -> Vec<String> {
        std::mem::take(&mut self.lines)
    }

    /// A short form for the status line (`train 120/500 ~40 s`).
    pub fn status(&self) -> String {
        match &self.last {
            Some(p) if p.stage == TrainingStage::Done => "trained".into(),
            Some(p) if p.total_epochs > 0 && p.done_epochs > 0 => {
                let left = p
                    .remaining_s()
                    .map(|s| format!(" ~{s:.0}s"))
                    .unwrap_or_default();
                format!("train {}/{}{left}", p.done_epochs, p.total_epochs)
            }
            Some(p) => format!("train {}", stage_name(p.stage)),
            None => "train starting".into(),
        }
    }

    /// Reads the progress file and the trainer's exit; the state now (once done or failed,
    /// that state from then on).
    pub fn poll(&mut self, sup: &mut Supervisor) -> TrainingState {
        if let Some(f) = &self.finished {
            return f.clone();
        }
        let state = self.poll_running(sup);
        if state != TrainingState::Running {
            self.finished = Some(state.clone());
        }
        state
    }

    fn poll_running(&mut self, sup: &mut Supervisor) -> TrainingState {
        match TrainerProgress::read(&self.progress) {
            Ok(Some(p)) => {
                let changed = self
                    .last
                    .as_ref()
                    .is_none_or(|l| l.stage != p.stage || l.done_epochs != p.done_epochs);
                if changed {
                    self.last_change = Instant::now();
                    self.on_change(&p);
                }
                self.last = Some(p);
            }
            Ok(None) => {}
            Err(e) => return TrainingState::Failed(e.to_string()),
        }
        if !sup.alive(self.id) {
            // Re-read: the last report may have been written just before the exit.
            if let Ok(Some(p)) = TrainerProgress::read(&self.progress) {
                self.last = Some(p);
            }
            let exit = sup.exit_of(self.id).cloned();
            let done = self.last.as_ref().and_then(|p| p.adapter.clone());
            return match (exit, done) {
                (Some(x), Some(a)) if x.clean() => {
                    self.lines.push(format!(
                        "trainer done in {:.1} s: adapter v{} at {}",
                        self.elapsed_s(),
                        a.version,
                        a.path.display()
                    ));
                    TrainingState::Done(a)
                }
                (x, _) => TrainingState::Failed(format!(
                    "trainer ended without an adapter ({}); log tail:\n{}",
                    x.map(|x| x.describe()).unwrap_or_default(),
                    super::tail(&sup.log_text(self.id), 15)
                )),
            };
        }
        let now = Instant::now();
        if now.duration_since(self.last_change) > STALL_LIMIT {
            return TrainingState::Failed(format!(
                "trainer made no progress for {} s ({})",
                STALL_LIMIT.as_secs(),
                self.status()
            ));
        }
        if let Some(d) = self.deadline
            && now > d
        {
            return TrainingState::Failed(format!(
                "trainer past its deadline ({}× its own predicted time + {} s): {} after {:.0} s",
                PACE_MARGIN,
                DEADLINE_SLACK.as_secs(),
                self.status(),
                self.elapsed_s()
            ));
        }
        if self.last_said.is_none_or(|t| t.elapsed() >= SAY_EVERY) {
            self.last_said = Some(now);
            self.lines.push(format!(
                "trainer: {} after {:.0} s",
                self.describe(),
                self.elapsed_s()
            ));
        }
        TrainingState::Running
    }

    fn on_change(&mut self, p: &TrainerProgress) {
        if self.deadline.is_none()
            && p.total_epochs > 0
            && p.done_epochs * 10 >= p.total_epochs
            && let Some(left) = p.remaining_s()
        {
            let d = Duration::from_secs_f64(left * PACE_MARGIN) + DEADLINE_SLACK;
            self.deadline = Some(Instant::now() + d);
            self.lines.push(format!(
                "trainer: {} epochs of {} in {:.0} s; about {left:.0} s to go, deadline in {:.0} s",
                p.done_epochs,
                p.total_epochs,
                self.elapsed_s(),
                d.as_secs_f64()
            ));
        }
    }

    fn describe(&self) -> String {
        match &self.last {
            Some(p) => {
                let loss = p
                    .loss
                    .map(|l| format!(", loss {l:.3e}"))
                    .unwrap_or_default();
                if p.epochs > 0 {
                    format!(
                        "{} epoch {}/{} ({} of {} in all{loss})",
                        stage_name(p.stage),
                        p.epoch,
                        p.epochs,
                        p.done_epochs,
                        p.total_epochs
                    )
                } else {
                    stage_name(p.stage).into()
                }
            }
            None => "starting".into(),
        }
    }
}

fn stage_name(s: TrainingStage) -> &'static str {
    match s {
        TrainingStage::Loading => "loading the episodes",
        TrainingStage::FlowEdit => "flow edit",
        TrainingStage::Gate => "gate",
        TrainingStage::Writing => "writing the package",
        TrainingStage::Done => "done",
    }
}
