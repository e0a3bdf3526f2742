//! The base policy the story runs: the one given on the command line, the bundled one
//! (`policies/pick-place/base`, shipped with the sources), one trained on the spot by an
//! earlier run (`data/packages/pick-place/base`), or one trained on the spot now from 8
//! scripted demonstrations (written there, so the next run finds it).

use super::options::DemoOptions;
use super::stack::RunLayout;
use super::supervisor::Supervisor;
use crate::report::ReportInput;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Where the bundled base policy lives.
pub const BUNDLED_POLICY: &str = "policies/pick-place/base";

/// Where a policy trained on the spot is written.
pub const SPOT_POLICY: &str = "data/packages/pick-place/base";

/// Demonstrations a policy trained on the spot learns from.
pub const SPOT_DEMONSTRATIONS: usize = 8;

fn is_package(p: &std::path::Path) -> bool {
    p.join("policy.toml").is_file()
}

/// The policy package to run; `None` (with the reason logged) when there is none and it could
/// not be trained.
pub fn base_policy(
    opts: &DemoOptions,
    layout: &RunLayout,
    sup: &mut Supervisor,
    stop: &Arc<AtomicBool>,
    report: &mut ReportInput,
) -> anyhow::Result<Option<PathBuf>> {
    if let Some(p) = &opts.policy {
        anyhow::ensure!(
            is_package(p),
            "{}: not a policy package (no policy.toml)",
            p.display()
        );
        report
            .log
            .push(format!("base policy: {} (given)", p.display()));
        return Ok(Some(p.clone()));
    }
    let bundled = PathBuf::from(BUNDLED_POLICY);
    if is_package(&bundled) {
        report
            .log
            .push(format!("base policy: {} (bundled)", bundled.display()));
        return Ok(Some(bundled));
    }
    let spot = PathBuf::from(SPOT_POLICY);
    if is_package(&spot) {
        report.log.push(format!(
            "base policy: {} (trained on the spot by an earlier run)",
            spot.display()
        ));
        return Ok(Some(spot));
    }
    let missing = layout.missing(&["scene-demos", "trainer"]);
    if !missing.is_empty() {
        report.log.push(format!(
            "not run: no bundled policy, and training one needs {} (not built)",
            missing.join(", ")
        ));
        return Ok(None);
    }
    let stopped = || stop.load(Ordering::Relaxed);
    let demos = layout.run_dir.join("demonstrations");
    println!(
        "flowcorrect-demo: no bundled policy; recording {SPOT_DEMONSTRATIONS} demonstrations and training one (minutes)"
    );
    let t = Instant::now();
    let id = sup.spawn(&layout.scene_demos(SPOT_DEMONSTRATIONS, opts.seed, &demos))?;
    while sup.wait(id, Duration::from_millis(200)).is_none() {
        if stopped() {
            return Ok(None);
        }
    }
    let exit = sup.exit_of(id).cloned();
    if !exit.as_ref().is_some_and(|e| e.clean()) {
        report.log.push(format!(
            "demonstrations failed ({}): {}",
            exit.map(|e| e.describe()).unwrap_or_default(),
            sup.log_text(id).lines().last().unwrap_or("")
        ));
        return Ok(None);
    }
    report.log.push(format!(
        "recorded {SPOT_DEMONSTRATIONS} demonstrations in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    let t = Instant::now();
    let epochs = opts.short.then_some(40);
    let id = sup.spawn(&layout.trainer_base(&demos.join(&layout.task), &spot, epochs))?;
    while sup.wait(id, Duration::from_millis(500)).is_none() {
        if stopped() {
            return Ok(None);
        }
    }
    let exit = sup.exit_of(id).cloned();
    if !exit.as_ref().is_some_and(|e| e.clean()) || !is_package(&spot) {
        report.log.push(format!(
            "base policy training failed ({}): {}",
            exit.map(|e| e.describe()).unwrap_or_default(),
            sup.log_text(id).lines().last().unwrap_or("")
        ));
        return Ok(None);
    }
    report.log.push(format!(
        "base policy trained on the spot in {:.1} s: {}",
        t.elapsed().as_secs_f64(),
        spot.display()
    ));
    Ok(Some(spot))
}
