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

use shm_types::Action;
use shm_types::dims::{ACTION_PERIOD_NS, CONTROL_PERIOD_NS, H_EXEC, H_PRED};
use shm_types::header::Header;
use shm_types::inference_to_rt::ActionChunk;
use shm_types::interpolation::interpolate_action;
use shm_types::rt_to_inference::ChunkRequest;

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
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            initial_latency_s: 0.2,
            latency_margin_s: 0.05,
            blend_s: 0.2,
            hold_timeout_s: 0.5,
            first_chunk_timeout_s: 10.0,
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
        Ok(())
    }
}

/// A chunk being executed, its wire actions converted once.
#[derive(Clone, Copy, Debug)]
pub struct ActiveChunk {
    /// Request sequence it answers.
    pub seq: u64,
    /// Time row `first` is due, ns.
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

/// The scheduler.
#[derive(Clone, Debug)]
pub struct ChunkSchedule {
    config: ScheduleConfig,
    current: Option<ActiveChunk>,
    next: Option<ActiveChunk>,
    previous: Option<ActiveChunk>,
    blend_from: Action,
    blend_start_ns: u64,
    blend_end_ns: u64,
    last_target: Action,
    hold_since_ns: Option<u64>,
    pending: Option<(u64, u64, u64)>,
    next_request_seq: u64,
    request_header_seq: u64,
    latencies_ns: [u64; LATENCY_WINDOW],
    latency_count: usize,
    last_step: Option<(u64, usize)>,
    /// Chunks accepted.
    pub accepted: u64,
    /// Chunks refused.
    pub refused: u64,
    /// Requests sent again because their chunk did not come in time.
    pub re_requests: u64,
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl ChunkSchedule {
    /// A scheduler holding `start` (the measured pose at start-up) until the first chunk.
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
            accepted: 0,
            refused: 0,
            re_requests: 0,
        }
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
        let Some((seq, start_ns, sent_ns)) = self.pending else {
            return refuse(self, ChunkRefusal::Unexpected);
        };
        if chunk.request_seq != seq || chunk.start_stamp_ns != start_ns {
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
        self.latencies_ns[self.latency_count % LATENCY_WINDOW] = now_ns.saturating_sub(sent_ns);
        self.latency_count += 1;
        self.pending = None;
        self.accepted += 1;
        self.next = Some(ActiveChunk {
            seq,
            start_ns,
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
        let start_ns = match (self.pending, &self.current) {
            // Outstanding and still in time: wait.
            (Some((_, start, _)), _) if now_ns < start + budget => return None,
            (Some(_), _) => {
                self.re_requests += 1;
                now_ns + budget
            }
            (None, Some(c)) => {
                let seam = c.start_ns + H_EXEC as u64 * ACTION_PERIOD_NS;
                // Ask one cycle early so the chunk can start exactly at the seam.
                if now_ns + budget + CONTROL_PERIOD_NS < seam {
                    return None;
                }
                seam.max(now_ns + budget)
            }
            (None, None) => now_ns + budget,
        };
        let seq = self.next_request_seq;
        self.next_request_seq += 1;
        self.request_header_seq += 1;
        self.pending = Some((seq, start_ns, now_ns));
        Some(ChunkRequest {
            header: Header::new(self.request_header_seq, now_ns),
            request_seq: seq,
            start_stamp_ns: start_ns,
            observation_stamp_ns,
            episode,
        })
    }

    /// The target at `now_ns`.
    pub fn target(&mut self, now_ns: u64) -> Target {
        if let Some(n) = self.next.filter(|n| now_ns >= n.start_ns) {
            self.blend_from = self.last_target;
            self.previous = self.current;
            self.current = Some(n);
            self.next = None;
            self.blend_start_ns = now_ns;
            self.blend_end_ns = now_ns + (self.config.blend_s * 1e9) as u64;
        }
        let (mut action, drive) = match &self.current {
            Some(c) if now_ns <= c.end_ns() => (c.at(now_ns), Drive::Chunk),
            Some(_) => (self.last_target, Drive::Holding),
            None => (self.last_target, Drive::WaitingForFirstChunk),
        };
        if drive == Drive::Chunk && now_ns < self.blend_end_ns {
            // The previous chunk past its last row holds that row.
            let from = match &self.previous {
                Some(p) => p.at(now_ns),
                None => self.blend_from,
            };
            let span = (self.blend_end_ns - self.blend_start_ns).max(1) as f64;
            let w = smoothstep((now_ns - self.blend_start_ns) as f64 / span);
            action = interpolate_action(&from, &action, w);
        }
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
            (Some(c), Drive::Chunk) => (c.seq, c.index_at(now_ns)),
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
