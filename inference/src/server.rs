//! The serving core, free of IO: answers a chunk request from the observation history with the
//! current policy and adapter, keeps the adapter history for rollback, and counts statistics.
//! Time comes from the clock passed in.

use crate::observation::{ObservationError, ObservationHistory};
use crate::recorder::Recorder;
use crate::seam::{SeamConfig, SeamMemory};
use crate::status::Stats;
use policy::runner::{Adapter, ChunkMatrix, GateMode, Observation, PolicyRunner, Sample};
use policy::seam_guide::SeamGuide;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use shm_types::Action;
use shm_types::clock::Clock;
use shm_types::dims::{ACTION_DIM, ACTION_PERIOD_NS, H_EXEC, H_PRED, K_OBS};
use shm_types::header::Header;
use shm_types::inference_to_rt::{ActionChunk, WireAction};
use shm_types::rt_to_inference::ChunkRequest;
use std::sync::mpsc::Sender;

/// Adapters kept for rollback.
pub const ROLLBACK_DEPTH: usize = 8;

/// Why a request got no chunk.
#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    /// The observation could not be built.
    #[error("no observation: {0}")]
    Observation(#[from] ObservationError),
    /// The policy run failed or gave a non-finite or degenerate result.
    #[error("policy run failed: {0}")]
    Policy(#[from] anyhow::Error),
    /// An action's 6D rotation is degenerate.
    #[error("action {0} of the chunk has a degenerate rotation")]
    Degenerate(usize),
}

/// The run-time guard on adapted chunks (off unless configured: `inference --guard-distance-m`):
/// an adapter whose chunk would take the arm too far from where it is, or whose run fails, is
/// rolled back before that chunk is sent, and the request is answered by what runs then.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdapterGuard {
    /// Largest distance from the measured TCP position to the chunk's row for the newest
    /// observation (the row due now), m.
    pub max_distance_m: f32,
    /// Largest distance between two consecutive rows (0.1 s apart), m.
    pub max_row_step_m: f32,
}

impl AdapterGuard {
    /// A guard at `max_distance_m`, consecutive rows at most as far apart. (A third of it
    /// until 2026-12-21: the bundled pick-and-place policy's own base chunks put consecutive
    /// rows up to 0.15 m apart in its opening moves, so at 0.25 m a working adapter was
    /// rolled back for what the base policy does.)
    pub fn new(max_distance_m: f32) -> Self {
        Self {
            max_distance_m,
            max_row_step_m: max_distance_m,
        }
    }

    /// Why the adapted `sample` for observation `obs` must not be sent, if it must not.
    pub fn check(&self, sample: &Sample, obs: &Observation) -> Option<GuardRefusal> {
        let dist = |a: &[f32], b: &[f32]| -> f32 {
            (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt()
        };
        let d = dist(&sample.actions[K_OBS - 1], &obs.proprio[K_OBS - 1]);
        // A NaN distance is refused too.
        if d.is_nan() || d > self.max_distance_m {
            return Some(GuardRefusal::FarFromRobot {
                distance_m: d,
                limit_m: self.max_distance_m,
            });
        }
        for (row, w) in sample.actions.windows(2).enumerate() {
            let step = dist(&w[1], &w[0]);
            if step.is_nan() || step > self.max_row_step_m {
                return Some(GuardRefusal::Jump {
                    row,
                    distance_m: step,
                    limit_m: self.max_row_step_m,
                });
            }
        }
        None
    }
}

/// Why an adapter was rolled back at run time.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum GuardRefusal {
    /// The adapted policy run failed (non-finite output or gate, a degenerate rotation).
    #[error("its policy run failed (non-finite or degenerate output)")]
    RunFailed,
    /// The row due now is too far from the measured TCP position.
    #[error("its chunk is {distance_m:.3} m from the measured TCP position (limit {limit_m:.3} m)")]
    FarFromRobot {
        /// Distance, m.
        distance_m: f32,
        /// The configured limit, m.
        limit_m: f32,
    },
    /// Two consecutive rows are too far apart.
    #[error("rows {row} and {} of its chunk are {distance_m:.3} m apart (limit {limit_m:.3} m)", row + 1)]
    Jump {
        /// The first of the two rows.
        row: usize,
        /// Distance, m.
        distance_m: f32,
        /// The limit, m.
        limit_m: f32,
    },
}

/// An adapter the guard rolled back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refused {
    /// Its id.
    pub adapter_id: u64,
    /// Its version.
    pub adapter_version: u32,
    /// Why.
    pub why: GuardRefusal,
}

/// The serving state.
pub struct Server {
    runner: PolicyRunner,
    history: ObservationHistory,
    obs: Observation,
    sample: Sample,
    rng: StdRng,
    x0: ChunkMatrix,
    seq: u64,
    previous: Vec<Adapter>,
    stats: Stats,
    recorder: Option<Recorder>,
    retire: Option<Sender<Adapter>>,
    guard: Option<AdapterGuard>,
    refused: Option<Refused>,
    guard_rollbacks: u64,
    /// The episode of the last request (0: none yet).
    episode: u64,
    seam: SeamConfig,
    served: SeamMemory,
    guide: SeamGuide,
}

/// How long before an episode's first request its observations may be stamped, ns: the robot
/// state rt-loop read in the same cycle, a little before it sent the request.
pub const EPISODE_START_SLACK_NS: u64 = 2 * shm_types::dims::CONTROL_PERIOD_NS;

/// Draws Gaussian noise into `x0`.
pub fn draw_x0(rng: &mut StdRng, x0: &mut ChunkMatrix) {
    x0.iter_mut()
        .flatten()
        .for_each(|v| *v = StandardNormal.sample(rng));
}

impl Server {
    /// A server over `runner`; x0 comes from a generator seeded with `seed`.
    pub fn new(runner: PolicyRunner, seed: u64) -> Self {
        let m = runner.dims().points_per_frame;
        Self {
            runner,
            history: ObservationHistory::new(),
            obs: Observation::zeros(m),
            sample: Sample::default(),
            rng: StdRng::seed_from_u64(seed),
            x0: [[0.0; ACTION_DIM]; H_PRED],
            seq: 0,
            previous: Vec::with_capacity(ROLLBACK_DEPTH + 1),
            stats: Stats::new(),
            recorder: None,
            retire: None,
            guard: None,
            refused: None,
            guard_rollbacks: 0,
            episode: 0,
            seam: SeamConfig::default(),
            served: SeamMemory::default(),
            guide: SeamGuide::NONE,
        }
    }

    /// How new chunks are guided by the chunk served before them ([`crate::seam`]).
    pub fn set_seam(&mut self, seam: SeamConfig) {
        self.seam = seam;
    }

    /// Guards every adapted chunk with `guard` (none: adapted chunks are sent as they come).
    pub fn set_guard(&mut self, guard: Option<AdapterGuard>) {
        self.guard = guard;
    }

    /// The newest adapter the guard rolled back since the last call, if any.
    pub fn take_refused(&mut self) -> Option<Refused> {
        self.refused.take()
    }

    /// Adapters the guard rolled back so far.
    pub fn guard_rollbacks(&self) -> u64 {
        self.guard_rollbacks
    }

    /// Records every chunk of a running episode through `recorder`.
    pub fn set_recorder(&mut self, recorder: Recorder) {
        self.recorder = Some(recorder);
    }

    /// Adapters taken out of service are sent here to be dropped off the serving thread.
    pub fn set_retire(&mut self, tx: Sender<Adapter>) {
        self.retire = Some(tx);
    }

    /// The observation history the input streams feed.
    pub fn history_mut(&mut self) -> &mut ObservationHistory {
        &mut self.history
    }

    /// The runner.
    pub fn runner(&self) -> &PolicyRunner {
        &self.runner
    }

    /// The runner, mutable (its encoder conditions training samples).
    pub fn runner_mut(&mut self) -> &mut PolicyRunner {
        &mut self.runner
    }

    /// Starts afresh, as for a new episode: empty observation history, x0 generator reseeded
    /// with `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.history = ObservationHistory::new();
        self.rng = StdRng::seed_from_u64(seed);
        self.episode = 0;
        self.served.forget();
    }

    /// Statistics so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Mutable statistics (for the status output's percentile scratch).
    pub fn stats_mut(&mut self) -> &mut Stats {
        &mut self.stats
    }

    /// The observation used by the last chunk.
    pub fn last_observation(&self) -> &Observation {
        &self.obs
    }

    /// Records dropped for want of a free recorder slot.
    pub fn records_dropped(&self) -> u64 {
        self.recorder.as_ref().map_or(0, Recorder::dropped)
    }

    fn retire(&mut self, a: Adapter) {
        if let Some(tx) = &self.retire {
            let _ = tx.send(a);
        }
    }

    /// Switches to `adapter` for the next chunk; the current one is kept for rollback.
    pub fn install(&mut self, adapter: Adapter) {
        if let Some(old) = self.runner.swap_adapter(Some(adapter)) {
            self.previous.push(old);
        }
        if self.previous.len() > ROLLBACK_DEPTH {
            let oldest = self.previous.remove(0);
            self.retire(oldest);
        }
    }

    /// Goes back to the adapter that ran before the current one (none if there was none).
    /// Returns whether anything changed.
    pub fn rollback(&mut self) -> bool {
        if self.runner.adapter().is_none() && self.previous.is_empty() {
            return false;
        }
        let prev = self.previous.pop();
        if let Some(cur) = self.runner.swap_adapter(prev) {
            self.retire(cur);
        }
        true
    }

    /// Runs the base policy alone from the next chunk on; the adapter is kept for rollback.
    pub fn unload(&mut self) {
        if let Some(cur) = self.runner.swap_adapter(None) {
            self.previous.push(cur);
        }
    }

    /// Answers `req` into `out`. Allocates nothing after warm-up apart from ONNX Runtime's run
    /// handles. On error `out` is left unusable and nothing should be sent.
    pub fn handle_request(
        &mut self,
        req: &ChunkRequest,
        clock: &dyn Clock,
        out: &mut ActionChunk,
    ) -> Result<(), ChunkError> {
        let t0 = clock.now_ns();
        let r = self.compute(req, out);
        let t1 = clock.now_ns();
        match &r {
            Ok(()) => {
                let us = ((t1 - t0) / 1000).min(u32::MAX as u64) as u32;
                out.latency_us = us;
                self.seq += 1;
                out.header = Header::new(self.seq, t1);
                self.stats.served(us, self.sample.gate_open);
                self.record(req, out.first_index);
            }
            Err(_) => self.stats.failed(),
        }
        r
    }

    fn compute(&mut self, req: &ChunkRequest, out: &mut ActionChunk) -> Result<(), ChunkError> {
        // The first request of a new episode starts its observations: what the camera and
        // the robot showed before belongs to the previous episode (on the simulator the
        // scene was reset between the two; on a robot the arm was brought home).
        if req.episode != 0 && req.episode != self.episode {
            self.history
                .begin_episode(req.header.stamp_ns.saturating_sub(EPISODE_START_SLACK_NS));
            self.episode = req.episode;
        }
        let stamp = if req.observation_stamp_ns == 0 {
            u64::MAX
        } else {
            req.observation_stamp_ns
        };
        self.history.build(stamp, &mut self.obs)?;
        draw_x0(&mut self.rng, &mut self.x0);
        let first = first_executed_row(req.start_stamp_ns, self.obs.stamps_ns[0]);
        self.served.guide(
            &self.seam,
            req.episode,
            req.start_stamp_ns,
            first,
            &mut self.guide,
        );
        // An adapter the guard refuses is rolled back and the same x0 run again with what runs
        // then (an older adapter, at last the base policy), so the request is still answered.
        loop {
            let run = self
                .runner
                .sample_guided(
                    &self.obs,
                    &self.x0,
                    GateMode::Auto,
                    Some(&self.guide),
                    &mut self.sample,
                )
                .map_err(ChunkError::from)
                .and_then(|()| {
                    fill_chunk(&self.sample, &self.x0, self.runner.policy_id(), out).map(|()| {
                        out.guide = self.guide.rows;
                        out.guide_weights = self.guide.weights;
                    })
                });
            let adapter = self.runner.adapter().map(|a| (a.id, a.version));
            let (Some(guard), Some((adapter_id, adapter_version))) = (self.guard, adapter) else {
                run?;
                break;
            };
            let why = match run {
                Err(_) => Some(GuardRefusal::RunFailed),
                Ok(()) => guard.check(&self.sample, &self.obs),
            };
            let Some(why) = why else { break };
            self.refused = Some(Refused {
                adapter_id,
                adapter_version,
                why,
            });
            self.guard_rollbacks += 1;
            self.rollback();
        }
        out.request_seq = req.request_seq;
        out.start_stamp_ns = req.start_stamp_ns;
        out.first_index = first;
        out.observation_stamp_ns = self.obs.stamps_ns[K_OBS - 1];
        self.served
            .remember(req.episode, req.start_stamp_ns, first, &self.sample.x_final);
        Ok(())
    }

    fn record(&mut self, req: &ChunkRequest, first_index: u32) {
        if req.episode == 0 {
            return;
        }
        let Some(rec) = self.recorder.as_mut() else {
            return;
        };
        let Some(mut slot) = rec.slot() else { return };
        slot.episode = req.episode;
        slot.seq = req.request_seq;
        slot.start_stamp_ns = req.start_stamp_ns;
        slot.first_index = first_index;
        slot.observation_stamp_ns = self.obs.stamps_ns[K_OBS - 1];
        slot.x0 = self.x0;
        slot.guide = self.guide;
        slot.a_base = self.sample.actions;
        slot.gate_alpha = self.sample.alpha;
        slot.gate_open = self.sample.gate_open;
        slot.policy_id = self.runner.policy_id();
        slot.adapter_id = self.sample.adapter_id;
        for (dst, src) in slot.frames.iter_mut().zip(self.history.last_frames()) {
            **dst = *src;
        }
        slot.proprio = self.obs.proprio;
        rec.submit(slot);
    }
}

/// The row of a chunk to execute first: the policy's row k is the action at
/// `oldest_stamp_ns + k · 0.1 s` (the horizon starts at the oldest observation frame), so the
/// row due at `start_stamp_ns` is the nearest one to `(start − oldest) / 0.1 s`, at least the
/// newest frame's row K − 1 and at most `H_PRED − H_EXEC` (so H_EXEC rows remain).
pub fn first_executed_row(start_stamp_ns: u64, oldest_stamp_ns: u64) -> u32 {
    let ahead = start_stamp_ns.saturating_sub(oldest_stamp_ns);
    let row = (ahead + ACTION_PERIOD_NS / 2) / ACTION_PERIOD_NS;
    row.clamp((K_OBS - 1) as u64, (H_PRED - H_EXEC) as u64) as u32
}

/// Fills a chunk's policy fields (ids, gate, actions, x0) from a sample.
pub fn fill_chunk(
    s: &Sample,
    x0: &ChunkMatrix,
    policy_id: u64,
    out: &mut ActionChunk,
) -> Result<(), ChunkError> {
    for (i, (w, a)) in out.actions.iter_mut().zip(s.actions.iter()).enumerate() {
        let action = Action::from_policy(a).ok_or(ChunkError::Degenerate(i))?;
        *w = WireAction::from_action(&action);
    }
    out.x0 = *x0;
    out.policy_id = policy_id;
    out.adapter_id = s.adapter_id;
    out.adapter_version = s.adapter_version;
    out.gate_open = s.gate_open as u32;
    out.gate_alpha = s.alpha;
    Ok(())
}
