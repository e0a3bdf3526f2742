//! Starting the story's processes: inference serving the policy (and an adapter, if given)
//! until it is ready ([`begin`]), and rollouts on their own without the story around them
//! ([`run_rollouts`], for `parity`).

use super::live::Live;
use super::{EpisodeWorld, RolloutPlan, Story, StoryOutcome, StorySettings};
use crate::host_stall::Stalls;
use crate::supervisor::Supervisor;
use crate::telemetry_tap::{Readiness, TelemetryTap};
use shm_types::bus::AdapterAnnouncer;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Starts inference (with the settings' adapter, if any) and waits for its readiness; the
/// story ready to run rollouts, `None` when it cannot begin (the reason said and kept).
pub(super) fn begin<'a>(
    s: &'a StorySettings,
    sup: &'a mut Supervisor,
    world: &'a mut dyn EpisodeWorld,
    stop: &'a Arc<AtomicBool>,
    live: &'a mut Live,
    out: &'a mut StoryOutcome,
) -> anyhow::Result<Option<Story<'a>>> {
    let stopped = || stop.load(Ordering::Relaxed);
    // Subscribed before inference starts: its first status sample is its readiness.
    let mut tap = TelemetryTap::open(&s.layout.prefix)?;
    let t = Instant::now();
    let mut spec = s.layout.inference(&s.policy, s.seed);
    if let Some(a) = &s.adapter {
        spec.args
            .extend(["--adapter".into(), a.display().to_string()]);
    }
    let inference = sup.spawn(&spec)?;
    let readiness = tap.wait_ready(
        Duration::from_secs(60),
        &mut || sup.alive(inference),
        &stopped,
    );
    if readiness != Readiness::Ready {
        if readiness == Readiness::Stopped {
            return Ok(None);
        }
        let why = format!(
            "inference did not get ready ({readiness:?}); its log:\n{}",
            sup.log_text(inference)
        );
        live.say(&mut out.report, why.clone());
        out.facts.failure = Some(why);
        return Ok(None);
    }
    out.report
        .timings
        .push(("inference start".into(), t.elapsed().as_secs_f64()));
    live.say(
        &mut out.report,
        match &s.adapter {
            Some(a) => format!(
                "inference ready with {} and the adapter {}",
                s.policy.display(),
                a.display()
            ),
            None => format!("inference ready with {}", s.policy.display()),
        },
    );
    let announcer = AdapterAnnouncer::open(&s.layout.prefix)?;
    let stalls = Stalls::start();
    if let Some(why) = stalls.not_running() {
        live.say(
            &mut out.report,
            format!("the machine's stalls are not measured ({why}): every stopped try counts"),
        );
    }
    Ok(Some(Story {
        s,
        sup,
        world,
        live,
        tap,
        inference,
        announcer,
        out,
        stop,
        next: 1,
        stalls,
    }))
}

/// Runs just `plans`, in order, on the live stack (inference serving the settings' policy and
/// adapter; no correction, no training): what [`run_story`] does before and after the swap,
/// for any positions and seeds. The outcome's `facts.complete` says whether every plan ran.
pub fn run_rollouts(
    s: &StorySettings,
    sup: &mut Supervisor,
    world: &mut dyn EpisodeWorld,
    stop: &Arc<AtomicBool>,
    plans: &[RolloutPlan],
) -> anyhow::Result<StoryOutcome> {
    let mut out = StoryOutcome::default();
    let mut live = Live::new(s.live_line);
    let result = (|| {
        std::fs::create_dir_all(s.layout.episodes())?;
        std::fs::create_dir_all(s.layout.inference_records())?;
        let Some(mut story) = begin(s, sup, world, stop, &mut live, &mut out)? else {
            return Ok(());
        };
        if story.rollouts(plans)? {
            story.out.facts.complete = true;
        }
        Ok(())
    })();
    out.report.telemetry = std::mem::take(&mut live.telemetry);
    result.map(|()| out)
}
