//! One rollout of the story: a fresh simulator, an rt-loop run, the scene with or without the
//! teacher, and the joined episode; what else goes on during it ([`During`]): the trainer
//! beside it, or the adapter's announcement once it runs on base chunks (sent by the demo's
//! own publisher, open since the story began: nothing starts or ends near the swap).

use super::super::episode_join::{EpisodeFacts, join_episode};
use super::super::supervisor::ChildId;
use super::training::{Training, TrainingState};
use super::{RolloutPlan, Story, tail};
use shm_types::episode::{Outcome, list_episodes};
use shm_types::trainer_progress::WrittenAdapter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How far before rt-loop's stop the story looks for a stall of the machine (the state
/// watchdog's 50 ms, the exit and the poll that notices it fit well inside).
const STALL_SPAN: Duration = Duration::from_secs(3);

/// The adapter is announced once the rollout has run this long and rt-loop has received
/// [`ANNOUNCE_AFTER_CHUNKS`] base chunks of it.
const ANNOUNCE_AFTER: Duration = Duration::from_secs(2);
/// Base chunks rt-loop must have received in the swap rollout before the announcement.
const ANNOUNCE_AFTER_CHUNKS: u64 = 2;
/// The swap rollout goes on at least this long after rt-loop's first adapted chunk (longer
/// than the 1 s after the swap in which deadline misses are counted) ...
const SWAP_HOLD: Duration = Duration::from_secs(2);
/// ... and until rt-loop has run this many adapted chunks.
const SWAP_ADAPTED_CHUNKS: usize = 3;
/// The swap rollout may run this much longer than `episode_s` waiting for the adapter.
const SWAP_EXTRA: Duration = Duration::from_secs(15);
/// How long a success must hold before a rollout ends.
const SUCCESS_HOLD: Duration = Duration::from_millis(1500);

/// What goes on during a rollout, and what came of it.
#[derive(Default)]
pub(super) struct During<'t> {
    /// The trainer running beside the rollout (polled; a failure ends the rollout).
    pub training: Option<&'t mut Training>,
    /// The training's state when the rollout ended.
    pub training_state: Option<TrainingState>,
    /// The adapter to announce once the rollout runs on base chunks.
    pub announce: Option<WrittenAdapter>,
    /// Seconds into the rollout at which the announcement was started.
    pub announced_at_s: Option<f64>,
    /// Seconds from the announcement to rt-loop's first adapted chunk (from telemetry).
    pub adapted_after_s: Option<f64>,
    announced: Option<Instant>,
    adapted: Option<Instant>,
    /// Sequence numbers of the adapted chunks rt-loop ran (from telemetry).
    adapted_seqs: Vec<u64>,
}

impl<'t> During<'t> {
    /// A rollout beside the running trainer.
    pub fn beside(training: &'t mut Training) -> Self {
        Self {
            training: Some(training),
            ..Self::default()
        }
    }

    /// The swap rollout: `announce` is announced once the rollout runs on base chunks.
    pub fn announcing(announce: WrittenAdapter) -> Self {
        Self {
            announce: Some(announce),
            ..Self::default()
        }
    }

    /// Called every tick of the rollout: polls the trainer, starts the announcement when due,
    /// notes the first adapted chunk. False when the rollout must end now.
    fn tick(&mut self, story: &mut Story<'_>, started: Instant) -> anyhow::Result<bool> {
        if let Some(t) = self.training.as_deref_mut()
            && !matches!(self.training_state, Some(TrainingState::Done(_)))
        {
            let state = t.poll(story.sup);
            for l in t.take_lines() {
                story.say(l);
            }
            story.live.status.trainer = Some(t.status());
            let failed = matches!(state, TrainingState::Failed(_));
            self.training_state = Some(state);
            if failed {
                return Ok(false);
            }
        }
        let fresh = story
            .live
            .latest
            .filter(|(_, at)| *at > started + Duration::from_millis(500))
            .map(|(t, _)| t);
        if self.announce.is_some()
            && started.elapsed() >= ANNOUNCE_AFTER
            && fresh
                .is_some_and(|t| t.chunks_received >= ANNOUNCE_AFTER_CHUNKS && t.adapter_id == 0)
            && let Some(a) = self.announce.take()
        {
            let reached = story.announcer.load(&a.path, a.version, &a.sha256)?;
            anyhow::ensure!(
                reached > 0,
                "no inference process listens on {}",
                story.announcer.service()
            );
            self.announced = Some(Instant::now());
            self.announced_at_s = Some(started.elapsed().as_secs_f64());
            story.say(format!(
                "announcing the adapter {:.1} s into the rollout",
                started.elapsed().as_secs_f64()
            ));
        }
        if let Some(at) = self.announced
            && let Some(t) = fresh.filter(|t| t.adapter_id != 0)
        {
            if self.adapted.is_none() {
                let now = Instant::now();
                self.adapted = Some(now);
                self.adapted_after_s = Some(now.duration_since(at).as_secs_f64());
            }
            if !self.adapted_seqs.contains(&t.chunk_seq) {
                self.adapted_seqs.push(t.chunk_seq);
            }
        }
        Ok(true)
    }

    /// Whether the rollout must go on whatever the scene says: the announcement is pending,
    /// or rt-loop has not yet run adapted chunks for [`SWAP_HOLD`] and
    /// [`SWAP_ADAPTED_CHUNKS`] of them.
    fn holds(&self, started: Instant, episode_s: f64) -> bool {
        let waiting = self.announce.is_some()
            || (self.announced.is_some()
                && (self.adapted.is_none_or(|t| t.elapsed() < SWAP_HOLD)
                    || self.adapted_seqs.len() < SWAP_ADAPTED_CHUNKS));
        waiting && started.elapsed() < Duration::from_secs_f64(episode_s) + SWAP_EXTRA
    }

    /// Whether the adapter was announced in this try.
    pub(super) fn was_announced(&self) -> bool {
        self.announced.is_some()
    }

    /// Made ready for a repeated try: an announcement already made is undone by the caller
    /// and made again.
    pub(super) fn reset_announcement(&mut self, adapter: WrittenAdapter) {
        self.announce = Some(adapter);
        self.announced = None;
        self.adapted = None;
        self.adapted_seqs.clear();
        self.announced_at_s = None;
        self.adapted_after_s = None;
    }
}

/// How the drive of a try ended.
struct Drive {
    /// rt-loop ended by itself.
    died: bool,
    /// When it did: the latest wake-up of a SCHED_FIFO thread within [`STALL_SPAN`] before,
    /// ms (`None` without the meter).
    host_stall_ms: Option<f64>,
    /// Why the story cannot go on (inference ended).
    fatal: Option<String>,
}

/// How one try of a rollout ended.
pub(super) enum Try {
    /// It ran; its joined episode.
    Finished(Box<shm_types::episode::Episode>),
    /// rt-loop stopped by itself (its recording, if any, kept aside): try again.
    RtLoopStopped {
        /// See [`Drive::host_stall_ms`].
        host_stall_ms: Option<f64>,
    },
    /// The story cannot go on (the reason said).
    CannotGoOn,
}

impl Story<'_> {
    /// One try of a rollout as episode `n`.
    pub(super) fn one_try(
        &mut self,
        n: u64,
        p: &RolloutPlan,
        during: &mut During<'_>,
    ) -> anyhow::Result<Try> {
        let s = self.s;
        let name = format!("{n:02}-{}-{}", p.phase.name(), p.position);
        self.live.status.phase = format!("{} {} #{n}", p.phase.name(), p.position);
        let sim = if s.simulated {
            let Some(id) = self.start_simulator()? else {
                return Ok(Try::CannotGoOn);
            };
            Some(id)
        } else {
            None
        };
        self.world.begin(
            p.xy,
            p.teacher && s.scripted_teacher,
            p.seed.unwrap_or(s.seed + n),
        )?;
        let rt = self.sup.spawn(&s.layout.rt_loop(
            n,
            &s.robot_host,
            s.simulated,
            s.rt_config.as_deref(),
        ))?;
        let started = Instant::now();
        let drive = self.drive(rt, during, started)?;
        let (outcome, presses) = self.end_try(n, rt, sim, drive.died)?;
        let rt_files = list_episodes(&s.layout.rt_records(n)).unwrap_or_default();
        let Some(rt_file) = rt_files.last() else {
            self.say(format!("rollout {n}: rt-loop recorded nothing"));
            if drive.died && drive.fatal.is_none() {
                return Ok(Try::RtLoopStopped {
                    host_stall_ms: drive.host_stall_ms,
                });
            }
            self.fail(
                drive
                    .fatal
                    .unwrap_or_else(|| format!("rollout {n}: rt-loop recorded nothing")),
            );
            return Ok(Try::CannotGoOn);
        };
        let episode = self.join_try(n, &name, p, outcome, drive.died, rt_file)?;
        self.say(format!(
            "rollout {name}: {outcome:?} after {:.1} s, {} steps, {} chunks, {} corrected steps, {presses} teacher presses",
            started.elapsed().as_secs_f64(),
            episode.steps.len(),
            episode.chunks.len(),
            episode.steps.iter().filter(|x| x.mask).count()
        ));
        if let Some(why) = drive.fatal {
            self.fail(why);
            return Ok(Try::CannotGoOn);
        }
        if let Some(TrainingState::Failed(why)) = &during.training_state {
            self.fail(why.clone());
            return Ok(Try::CannotGoOn);
        }
        Ok(if drive.died {
            Try::RtLoopStopped {
                host_stall_ms: drive.host_stall_ms,
            }
        } else {
            Try::Finished(Box::new(episode))
        })
    }

    /// Starts the simulator for a try and waits until its ports accept connections; `None`
    /// when it did not start (the story fails, the reason said).
    fn start_simulator(&mut self) -> anyhow::Result<Option<ChildId>> {
        let id = self.sup.spawn(&self.s.layout.ur_sim())?;
        let dashboard = self.s.layout.simulator_dashboard();
        let deadline = Instant::now() + Duration::from_secs(10);
        let listening = loop {
            let probe =
                std::net::TcpStream::connect_timeout(&dashboard, Duration::from_millis(100));
            if probe.is_ok() {
                break true;
            }
            let stopping = self.stop.load(std::sync::atomic::Ordering::Relaxed);
            if stopping || !self.sup.alive(id) || Instant::now() >= deadline {
                break false;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        if !listening {
            let why = format!(
                "simulator did not start: {}",
                tail(&self.sup.log_text(id), 10)
            );
            self.fail(why);
            return Ok(None);
        }
        Ok(Some(id))
    }

    /// Runs the try until the user stops, rt-loop or inference ends, the trainer fails, or
    /// the scene's success has held (or the episode's time is up) with nothing holding the
    /// rollout on.
    fn drive(
        &mut self,
        rt: ChildId,
        during: &mut During<'_>,
        started: Instant,
    ) -> anyhow::Result<Drive> {
        let episode_s = self.s.episode_s;
        let mut success_since: Option<Instant> = None;
        let mut drive = Drive {
            died: false,
            host_stall_ms: None,
            fatal: None,
        };
        while !self.stopped() {
            self.tick();
            if !self.sup.alive(rt) {
                drive.died = true;
                drive.host_stall_ms = self.stalls.worst_ms_within(Instant::now(), STALL_SPAN);
                break;
            }
            if !self.sup.alive(self.inference) {
                drive.fatal = Some(format!(
                    "inference ended: {}",
                    tail(&self.sup.log_text(self.inference), 10)
                ));
                break;
            }
            if !during.tick(self, started)? {
                break;
            }
            let holds = during.holds(started, episode_s);
            if self.world.success_now() {
                let since = *success_since.get_or_insert_with(Instant::now);
                if since.elapsed() > SUCCESS_HOLD && !holds {
                    break;
                }
            }
            if started.elapsed().as_secs_f64() > episode_s && !holds {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(drive)
    }

    /// Ends the try: rt-loop first (it brings the robot to rest and finishes its recording),
    /// then the simulator and the scene. The outcome (aborted when the user stopped) and the
    /// teacher's presses; the outcome goes on the status line.
    fn end_try(
        &mut self,
        n: u64,
        rt: ChildId,
        sim: Option<ChildId>,
        died: bool,
    ) -> anyhow::Result<(Outcome, u32)> {
        let rt_exit = self.sup.stop(rt, Duration::from_secs(5));
        if let Some(id) = sim {
            self.sup.stop(id, Duration::from_secs(3));
        }
        let outcome = self.world.end()?;
        let presses = self.world.presses();
        self.tick();
        if died {
            let msg = format!(
                "rt-loop of rollout {n} ended by itself ({}); log tail:\n{}",
                rt_exit.map(|e| e.describe()).unwrap_or_default(),
                tail(&self.sup.log_text(rt), 12)
            );
            self.say(msg);
        }
        let outcome = if self.stopped() {
            Outcome::Aborted
        } else {
            outcome
        };
        self.live.status.outcomes.push(match outcome {
            Outcome::Success => 'S',
            Outcome::Failure => 'F',
            Outcome::Aborted => 'A',
        });
        Ok((outcome, presses))
    }

    /// Joins rt-loop's recording of the try (`rt_file`) and inference's into the episode file
    /// `<name>.mcap`; a stopped try's is kept, but out of the trainer's data and the story's
    /// episodes (in `episodes/stopped/`).
    fn join_try(
        &self,
        n: u64,
        name: &str,
        p: &RolloutPlan,
        outcome: Outcome,
        died: bool,
        rt_file: &Path,
    ) -> anyhow::Result<shm_types::episode::Episode> {
        let s = self.s;
        let inf_file = find_inference_record(&s.layout.inference_records(), n);
        let facts = EpisodeFacts {
            task: s.layout.task.clone(),
            seed: p.seed.unwrap_or(s.seed + n),
            outcome,
            labels: vec![
                format!("phase:{}", p.phase.name()),
                position_label(&p.position),
                format!("rollout:{n}"),
            ],
            config_hash: String::new(),
        };
        let folder = if died {
            s.layout.episodes().join("stopped")
        } else {
            s.layout.episodes()
        };
        std::fs::create_dir_all(&folder)?;
        let joined = folder.join(format!("{name}.mcap"));
        join_episode(rt_file, inf_file.as_deref(), &facts, &joined)
    }

    /// One tick of the live status.
    pub(super) fn tick(&mut self) {
        self.live.tick(&mut self.tap);
        self.stalls.read(Instant::now());
    }
}

/// Inference's record of episode `n` (`inference-<n>.mcap`, or a name starting
/// `inference-<n>-`: inference never overwrites a record, so a reused episode number gets a
/// new file beside the old one). Of several, the one written last: the record of the run that
/// just ended.
pub fn find_inference_record(dir: &Path, n: u64) -> Option<PathBuf> {
    let exact = format!("inference-{n}.mcap");
    let prefix = format!("inference-{n}-");
    list_episodes(dir)
        .ok()?
        .into_iter()
        .filter(|p| {
            p.file_name().is_some_and(|f| {
                let f = f.to_string_lossy();
                f == exact || f.starts_with(&prefix)
            })
        })
        .max_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
}

/// The label of a rollout at the story's position `position` (`hard`, `easy`).
pub fn position_label(position: &str) -> String {
    format!("position:{position}")
}
