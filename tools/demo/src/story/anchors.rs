//! The anchor rollouts recorded before the story (simulated clock, `scene-anchors`).

use super::super::supervisor::Supervisor;
use super::{Live, StoryOutcome, StorySettings, tail};
use std::time::{Duration, Instant};

/// Records the anchor rollouts into the episodes folder (the trainer's data); false when that
/// failed or was stopped (the reason logged).
pub(super) fn record_anchors(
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
        let why = format!("anchor rollouts failed: {}", tail(&log, 6));
        live.say(&mut out.report, why.clone());
        out.facts.failure = Some(why);
        return Ok(false);
    }
    live.say(&mut out.report, tail(&log, 1));
    out.report
        .timings
        .push(("anchor rollouts".into(), t.elapsed().as_secs_f64()));
    Ok(true)
}
