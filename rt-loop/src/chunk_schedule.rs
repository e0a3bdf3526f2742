//! Chunk scheduling and interpolation: which action chunk drives the robot now, the 125 Hz
//! target interpolated from its 10 Hz actions by time, when to request the next chunk, and the
//! blend across the seam between two chunks.
//!
//! Row `first_index + k` of a chunk is the target at `start + k · 0.1 s` (the rows before
//! `first_index` lie in the past: the policy's horizon starts at its oldest observation);
//! between two actions the target moves linearly in position and by slerp in rotation. A chunk
//! runs for `H_EXEC` actions from `first_index`; the next one starts at `start + H_EXEC · 0.1 s` and is requested at that time minus the
//! measured inference latency (the largest of the last few) minus a margin. At the switch the
//! target blends from the old trajectory to the new one over `blend_s` (smoothstep weight),
//! so a new chunk that disagrees with the old one where they overlap causes no jump. A late
//! chunk leaves the old one running into its overlap actions (up to `H_PRED`), then the
//! target holds; a late chunk blends in from wherever the target is.
//!
//! The rows' times above are on the *chunk clock*. Unpaced (`pace_fraction = 0`) it is the
//! wall clock. Paced ([`pace`]), it runs slower wherever the target would move faster than the
//! given fraction of the envelope's speeds, so the target keeps the policy's path at a speed the
//! robot can follow; the wall clock then leads the chunk clock by a lag that grows while the
//! policy asks for more. Requests carry wall-clock stamps (the inference process sets the
//! chunk's first row from the observation's stamp), converted with the lag at the time of the
//! request; timeouts are in wall time.

pub mod pace;

use shm_types::Action;
use shm_types::dims::{ACTION_PERIOD_NS, CONTROL_PERIOD_NS, H_EXEC, H_PRED};
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::interpolation::interpolate_action;
use shm_types::rt_to_inference::ChunkRequest;

pub use pace::{PaceLimit, PacedSpeed};

/// Scheduling parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Inference latency assumed before any chunk was measured, s.
    pub initial_latency_s: f64,
    /// Margin added to the measured latency when requesting, s.
    pub latency_margin_s: f64,
    /// Length of the blend across a chunk seam, s.
    pub blend_s: f64,
    /// How long the target may hold without a chunk before the loop stops the robot, s.
    pub hold_timeout_s: f64,
    /// How long to wait for the first chunk before stopping, s.
    pub first_chunk_timeout_s: f64,
    /// Paces the chunk clock so the target moves at most this fraction of the envelope's
    /// speed and angular speed (0 < f ≤ 1); 0 reads the rows on the wall clock. Paced, a
    /// chunk's rows no longer run at their wall-clock times, which inference's seam guidance
    /// (rows aligned by the requests' stamps) and the trainer's correction join (each step
    /// checked against its row's time) both assume: use it with neither.
    pub pace_fraction: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            initial_latency_s: 0.2,
            latency_margin_s: 0.05,
            blend_s: 0.2,
            hold_timeout_s: 0.5,
            first_chunk_timeout_s: 10.0,
            pace_fraction: 0.0,
        }
    }
}

impl ScheduleConfig {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), String> {
        let items = [
            ("initial_latency_s", self.initial_latency_s),
            ("latency_margin_s", self.latency_margin_s),
            ("blend_s", self.blend_s),
            ("hold_timeout_s", self.hold_timeout_s),
            ("first_chunk_timeout_s", self.first_chunk_timeout_s),
        ];
        for (name, v) in items {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("schedule.{name} must be finite and >= 0, got {v}"));
            }
        }
        let f = self.pace_fraction;
        if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
            return Err(format!("schedule.pace_fraction must be in [0, 1], got {f}"));
        }
        Ok(())
    }
}

/// A chunk being executed, its wire actions converted once.
#[derive(Clone, Copy, Debug)]
pub struct ActiveChunk {
    /// Request sequence it answers.
    pub seq: u64,
    /// Time row `first` is due on the chunk clock, ns.
    pub start_ns: u64,
    /// The row executed first.
    pub first: usize,
    /// The actions.
    pub actions: [Action; H_PRED],
}

impl ActiveChunk {
    /// End of the time the chunk covers (its last action), ns.
    pub fn end_ns(&self) -> u64 {
        self.start_ns + (H_PRED - 1 - self.first) as u64 * ACTION_PERIOD_NS
    }

    /// Time row `k` (at least `first`) is due, ns.
    fn due_ns(&self, k: usize) -> u64 {
        self.start_ns + (k - self.first) as u64 * ACTION_PERIOD_NS
    }

    /// Row of the action interval at `t_ns` (clamped to `first ..= H_PRED − 1`).
    pub fn index_at(&self, t_ns: u64) -> usize {
        let since_row0 =
            (t_ns + self.first as u64 * ACTION_PERIOD_NS).saturating_sub(self.start_ns);
        ((since_row0 / ACTION_PERIOD_NS) as usize).clamp(self.first, H_PRED - 1)
    }

    /// Interpolated target at `t_ns` (held at the ends).
    pub fn at(&self, t_ns: u64) -> Action {
        let k = self.index_at(t_ns);
        if k + 1 >= H_PRED {
            return self.actions[H_PRED - 1];
        }
        let t0 = self.due_ns(k);
        let s = t_ns.saturating_sub(t0) as f64 / ACTION_PERIOD_NS as f64;
        interpolate_action(&self.actions[k], &self.actions[k + 1], s)
    }
}

/// What drives the target this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Drive {
    /// No chunk yet (holding the start pose).
    WaitingForFirstChunk,
    /// A chunk drives the target.
    Chunk,
    /// The chunk ran out; the target holds.
    Holding,
    /// Held longer than allowed: the robot must stop.
    Starved,
}

/// The target of one cycle.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// The base action (before correction).
    pub action: Action,
    /// What drives it.
    pub drive: Drive,
    /// Sequence of the chunk driving it (0 when none).
    pub chunk_seq: u64,
    /// Index of the action interval in that chunk.
    pub index_in_chunk: u32,
    /// This cycle entered a new action interval (an executed step to record).
    pub new_step: bool,
}

/// Why an offered chunk was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkRefusal {
    /// It answers no outstanding request.
    Unexpected,
    /// It carries non-finite numbers, a degenerate rotation or a first row past
    /// `H_PRED − H_EXEC`.
    Invalid,
    /// Its header has another layout version.
    Layout,
}

const LATENCY_WINDOW: usize = 8;

/// An outstanding request.
#[derive(Clone, Copy, Debug)]
struct Pending {
    seq: u64,
    /// The request's start stamp, wall clock, ns.
    start_wall_ns: u64,
    /// The same start on the chunk clock, ns.
    start_ns: u64,
    /// When the request was made, wall clock, ns.
    sent_ns: u64,
}

/// The scheduler.
#[derive(Clone, Debug)]
pub struct ChunkSchedule {
    config: ScheduleConfig,
    current: Option<ActiveChunk>,
    next: Option<ActiveChunk>,
    previous: Option<ActiveChunk>,
    blend_from: Action,
    /// The blend's start and end on the chunk clock, ns.
    blend_start_ns: u64,
    blend_end_ns: u64,
    last_target: Action,
    hold_since_ns: Option<u64>,
    pending: Option<Pending>,
    next_request_seq: u64,
    request_header_seq: u64,
    latencies_ns: [u64; LATENCY_WINDOW],
    latency_count: usize,
    last_step: Option<(u64, usize)>,
    pace: Option<PaceLimit>,
    speed: PacedSpeed,
    /// The chunk clock at the last target, ns.
    clock_ns: u64,
    /// The wall clock at the last target, ns.
    last_now_ns: u64,
    /// Chunks accepted.
    pub accepted: u64,
    /// Chunks refused.
    pub refused: u64,
    /// Requests sent again because their chunk did not come in time.
    pub re_requests: u64,
    /// Cycles in which the chunk clock ran slower than the wall clock (paced only).
    pub paced: u64,
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl ChunkSchedule {
    /// A scheduler holding `start` (the measured pose at start-up) until the first chunk, its
    /// chunk clock on the wall clock (see [`Self::paced`]).
    pub fn new(config: ScheduleConfig, start: Action, now_ns: u64) -> Self {
        Self {
            config,
            current: None,
            next: None,
            previous: None,
            blend_from: start,
            blend_start_ns: 0,
            blend_end_ns: 0,
            last_target: start,
            hold_since_ns: Some(now_ns),
            pending: None,
            next_request_seq: 1,
            request_header_seq: 0,
            latencies_ns: [0; LATENCY_WINDOW],
            latency_count: 0,
            last_step: None,
            pace: None,
            speed: PacedSpeed::default(),
            clock_ns: now_ns,
            last_now_ns: now_ns,
            accepted: 0,
            refused: 0,
            re_requests: 0,
            paced: 0,
        }
    }

    /// The same scheduler with its chunk clock paced to `limit` (`None`: the wall clock).
    pub fn paced(mut self, limit: Option<PaceLimit>) -> Self {
        self.pace = limit;
        self
    }

    /// How far the wall clock leads the chunk clock, ns (0 unpaced).
    pub fn lag_ns(&self) -> u64 {
        self.last_now_ns.saturating_sub(self.clock_ns)
    }

    /// Latency budget used for requests: largest of the recent measurements (or the initial
    /// guess) plus the margin, ns.
    pub fn latency_budget_ns(&self) -> u64 {
        let measured = self.latencies_ns[..self.latency_count.min(LATENCY_WINDOW)]
            .iter()
            .max();
        let base = measured
            .copied()
            .unwrap_or((self.config.initial_latency_s * 1e9) as u64);
        base + (self.config.latency_margin_s * 1e9) as u64
    }

    /// The chunk executing now.
    pub fn current(&self) -> Option<&ActiveChunk> {
        self.current.as_ref()
    }

    /// Offers a received chunk at `now_ns`.
    pub fn offer(&mut self, chunk: &ActionChunk, now_ns: u64) -> Result<(), ChunkRefusal> {
        let refuse = |s: &mut Self, r| {
            s.refused += 1;
            Err(r)
        };
        if !chunk.header.is_current() {
            return refuse(self, ChunkRefusal::Layout);
        }
        let Some(pending) = self.pending else {
            return refuse(self, ChunkRefusal::Unexpected);
        };
        if chunk.request_seq != pending.seq || chunk.start_stamp_ns != pending.start_wall_ns {
            return refuse(self, ChunkRefusal::Unexpected);
        }
        if !chunk.is_finite() || chunk.first_index as usize > H_PRED - H_EXEC {
            return refuse(self, ChunkRefusal::Invalid);
        }
        let mut actions = [Action::default(); H_PRED];
        for (a, w) in actions.iter_mut().zip(chunk.actions.iter()) {
            *a = w.to_action();
            if !a.is_finite() {
                return refuse(self, ChunkRefusal::Invalid);
            }
        }
        self.latencies_ns[self.latency_count % LATENCY_WINDOW] =
            now_ns.saturating_sub(pending.sent_ns);
        self.latency_count += 1;
        self.pending = None;
        self.accepted += 1;
        self.next = Some(ActiveChunk {
            seq: pending.seq,
            start_ns: pending.start_ns,
            first: chunk.first_index as usize,
            actions,
        });
        Ok(())
    }

    /// The request to publish this cycle, if one is due. `observation_stamp_ns` is the stamp of
    /// the newest robot state; `episode` is copied into the request.
    pub fn poll_request(
        &mut self,
        now_ns: u64,
        observation_stamp_ns: u64,
        episode: u64,
    ) -> Option<ChunkRequest> {
        if self.next.is_some() {
            return None;
        }
        let budget = self.latency_budget_ns();
        let lag = self.lag_ns();
        let clock = now_ns.saturating_sub(lag);
        let start_ns = match (self.pending, &self.current) {
            // Outstanding and still in time: wait.
            (Some(p), _) if now_ns < p.start_wall_ns + budget => return None,
            (Some(_), _) => {
                self.re_requests += 1;
                clock + budget
            }
            (None, Some(c)) => {
                let seam = c.start_ns + H_EXEC as u64 * ACTION_PERIOD_NS;
                // Ask one cycle early so the chunk can start exactly at the seam.
                if clock + budget + CONTROL_PERIOD_NS < seam {
                    return None;
                }
                seam.max(clock + budget)
            }
            (None, None) => clock + budget,
        };
        let seq = self.next_request_seq;
        self.next_request_seq += 1;
        self.request_header_seq += 1;
        let start_wall_ns = start_ns + lag;
        self.pending = Some(Pending {
            seq,
            start_wall_ns,
            start_ns,
            sent_ns: now_ns,
        });
        Some(ChunkRequest {
            header: Header::new(self.request_header_seq, now_ns),
            request_seq: seq,
            start_stamp_ns: start_wall_ns,
            observation_stamp_ns,
            episode,
        })
    }

    /// The target on the chunk clock at `clock_ns` as the chunks stand (no switch to the
    /// next one): the current chunk's, blended from the previous one across the seam; `None`
    /// when no chunk drives it.
    fn reference(&self, clock_ns: u64) -> Option<Action> {
        let c = self.current.as_ref().filter(|c| clock_ns <= c.end_ns())?;
        let action = c.at(clock_ns);
        if clock_ns >= self.blend_end_ns {
            return Some(action);
        }
        // The previous chunk past its last row holds that row.
        let from = match &self.previous {
            Some(p) => p.at(clock_ns),
            None => self.blend_from,
        };
        let span = (self.blend_end_ns - self.blend_start_ns).max(1) as f64;
        let w = smoothstep(clock_ns.saturating_sub(self.blend_start_ns) as f64 / span);
        Some(interpolate_action(&from, &action, w))
    }

    /// How far the chunk clock moves over `dt_ns` of wall time: all of it unpaced or with no
    /// chunk driving, less where the target would outrun the pace limit.
    fn advance_ns(&mut self, dt_ns: u64) -> u64 {
        let Some(limit) = self.pace else {
            return dt_ns;
        };
        let current = self.current.as_ref();
        let probe = current.map(|c| (self.clock_ns + dt_ns).min(c.end_ns()));
        let (Some(c), Some(from), Some(to)) = (
            current,
            self.reference(self.clock_ns),
            probe.and_then(|t| self.reference(t)),
        ) else {
            // No chunk drives the target: the clock keeps the wall's, from rest.
            self.speed = PacedSpeed::default();
            return dt_ns;
        };
        let brake = limit.braking_speed(c, c.index_at(self.clock_ns), &from.pose.position);
        let (rate, speed) = limit.rate(&from, &to, dt_ns as f64 * 1e-9, self.speed, brake);
        self.speed = speed;
        if rate < 1.0 {
            self.paced += 1;
        }
        (dt_ns as f64 * rate) as u64
    }

    /// The target at `now_ns` (wall clock).
    pub fn target(&mut self, now_ns: u64) -> Target {
        let dt_ns = now_ns.saturating_sub(self.last_now_ns);
        self.last_now_ns = self.last_now_ns.max(now_ns);
        self.clock_ns += self.advance_ns(dt_ns);
        let clock = self.clock_ns;
        if let Some(mut n) = self.next.filter(|n| clock >= n.start_ns) {
            if self.pace.is_some() {
                n.anchor(&self.last_target.pose, clock);
            }
            self.blend_from = self.last_target;
            self.previous = self.current;
            self.current = Some(n);
            self.next = None;
            self.blend_start_ns = clock;
            self.blend_end_ns = clock + (self.config.blend_s * 1e9) as u64;
        }
        let (action, drive) = match (self.reference(clock), &self.current) {
            (Some(a), _) => (a, Drive::Chunk),
            (None, Some(_)) => (self.last_target, Drive::Holding),
            (None, None) => (self.last_target, Drive::WaitingForFirstChunk),
        };
        let drive = match drive {
            Drive::Chunk => {
                self.hold_since_ns = None;
                Drive::Chunk
            }
            d => {
                let since = *self.hold_since_ns.get_or_insert(now_ns);
                let limit = if d == Drive::WaitingForFirstChunk {
                    self.config.first_chunk_timeout_s
                } else {
                    self.config.hold_timeout_s
                };
                if now_ns.saturating_sub(since) as f64 > limit * 1e9 {
                    Drive::Starved
                } else {
                    d
                }
            }
        };
        self.last_target = action;
        let (chunk_seq, index) = match (&self.current, drive) {
            (Some(c), Drive::Chunk) => (c.seq, c.index_at(clock)),
            (Some(c), _) => (c.seq, H_PRED - 1),
            (None, _) => (0, 0),
        };
        let new_step = drive == Drive::Chunk && self.last_step != Some((chunk_seq, index));
        if new_step {
            self.last_step = Some((chunk_seq, index));
        }
        Target {
            action,
            drive,
            chunk_seq,
            index_in_chunk: index as u32,
            new_step,
        }
    }
}
