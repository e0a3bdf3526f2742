//! How many tries a rollout gets: rt-loop stopping the robot by itself (stale robot state, a
//! protective stop) repeats the rollout, and a try that followed a stall of the machine
//! itself (the demo's own SCHED_FIFO meter, [`crate::host_stall`]) does not count.

use super::rollout::{During, Try};
use super::{RolloutPlan, Story};
use crate::report::StoryEpisode;
use crate::story_file::{HOST_STALL_MS, StoppedTry};
use std::time::{Duration, Instant};

/// Tries of one rollout when rt-loop stopped by itself ...
const ROLLOUT_TRIES: u32 = 3;
/// ... not counting up to this many tries in which the machine held real-time threads off
/// beyond [`HOST_STALL_MS`] just before the stop.
const HOST_STALL_TRIES: u32 = 6;
/// After a stall of the machine the next try waits for this long a quiet spell ...
const SETTLE_QUIET: Duration = Duration::from_secs(1);
/// ... but no longer than this.
const SETTLE_MAX: Duration = Duration::from_secs(10);

impl Story<'_> {
    /// Runs the rollout planned as `p` as the next episode. When rt-loop stops the robot by
    /// itself (stale robot state after a stall of the machine, a protective stop) the rollout
    /// is repeated as the next episode number, up to [`ROLLOUT_TRIES`] tries, the stopped
    /// try's recording kept aside in `episodes/stopped/` (an announcement made during it is
    /// undone and made again in the next try). A try in which the machine itself held
    /// real-time threads off just before the stop ([`HOST_STALL_MS`], measured by the demo's
    /// own SCHED_FIFO meter) does not count, up to [`HOST_STALL_TRIES`] of them; the next one
    /// waits for a quiet spell. Every stopped try goes into `story.json`. `None` when the
    /// story cannot go on (the reason said).
    pub(super) fn rollout(
        &mut self,
        p: &RolloutPlan,
        during: &mut During<'_>,
    ) -> anyhow::Result<Option<StoryEpisode>> {
        let announce_spec = during.announce.clone();
        let (mut own, mut host) = (0u32, 0u32);
        loop {
            let n = self.next;
            self.next += 1;
            let host_stall_ms = match self.one_try(n, p, during)? {
                Try::Finished(episode) => {
                    return Ok(Some(StoryEpisode {
                        name: format!("{n:02}-{}-{}", p.phase.name(), p.position),
                        phase: p.phase,
                        position: p.position.clone(),
                        episode: *episode,
                    }));
                }
                Try::CannotGoOn => return Ok(None),
                Try::RtLoopStopped { host_stall_ms } => host_stall_ms,
            };
            let host_caused =
                host_stall_ms.is_some_and(|ms| ms > HOST_STALL_MS) && host < HOST_STALL_TRIES;
            self.out.facts.stopped_tries.push(StoppedTry {
                episode: n,
                host_stall_ms,
                host_caused,
            });
            if host_caused {
                host += 1;
                self.say(format!(
                    "rollout {n}: a real-time thread of this machine was held off {:.0} ms just before rt-loop stopped (the machine stalled, not the stack): the try does not count",
                    host_stall_ms.unwrap_or_default()
                ));
                self.settle();
            } else {
                own += 1;
            }
            if self.stopped() {
                return Ok(None);
            }
            if own >= ROLLOUT_TRIES {
                self.fail(format!(
                    "rollout {n}: rt-loop stopped by itself in {ROLLOUT_TRIES} tries ({host} more after stalls of the machine did not count)"
                ));
                return Ok(None);
            }
            if let Some(adapter) = announce_spec.clone()
                && during.was_announced()
            {
                self.say("undoing the announcement before the rollout is repeated".into());
                self.announcer.unload()?;
                during.reset_announcement(adapter);
            }
            self.say(format!(
                "rollout {n} is repeated (try {} of {ROLLOUT_TRIES} that count)",
                own + 1
            ));
        }
    }

    /// Waits (at most [`SETTLE_MAX`]) until the machine has held no real-time thread off
    /// beyond [`HOST_STALL_MS`] for [`SETTLE_QUIET`].
    fn settle(&mut self) {
        let started = Instant::now();
        while !self.stopped() && started.elapsed() < SETTLE_MAX {
            std::thread::sleep(Duration::from_millis(100));
            self.tick();
            let quiet = started.elapsed() >= SETTLE_QUIET
                && self
                    .stalls
                    .worst_ms_within(Instant::now(), SETTLE_QUIET)
                    .is_none_or(|ms| ms <= HOST_STALL_MS);
            if quiet {
                return;
            }
        }
    }
}
