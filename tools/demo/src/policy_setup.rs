//! The base policy the story runs: the one given on the command line, the bundled one
//! (`policies/pick-place/base`, shipped with the sources), one trained on the spot by an
//! earlier run (`data/packages/pick-place/base`), or one trained on the spot now from 8
//! scripted demonstrations (written there, so the next run finds it).

use super::options::DemoOptions;
use super::stack::RunLayout;
use super::supervisor::{ChildId, Supervisor};
use crate::report::ReportInput;
use std::path::{Path, PathBuf};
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
    if let Some(p) = existing_policy(opts, report)? {
        return Ok(Some(p));
    }
    let missing = layout.missing(&["scene-demos", "trainer"]);
    if !missing.is_empty() {
        report.log.push(format!(
            "not run: no bundled policy, and training one needs {} (not built)",
            missing.join(", ")
        ));
        return Ok(None);
    }
    let demos = layout.run_dir.join("demonstrations");
    println!(
        "flowcorrect-demo: no bundled policy; recording {SPOT_DEMONSTRATIONS} demonstrations and training one (minutes)"
    );
    if !record_demonstrations(opts, layout, sup, stop, &demos, report)? {
        return Ok(None);
    }
    train_on_the_spot(opts, layout, sup, stop, &demos, report)
}

/// A policy package that is there already: the given one (an error when it is no package),
/// the bundled one, or one trained on the spot by an earlier run.
fn existing_policy(
    opts: &DemoOptions,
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
    Ok(None)
}

/// Waits for the child to end, looking every `poll`; `false` when the user stopped the run
/// first.
fn wait_unless_stopped(
    sup: &mut Supervisor,
    id: ChildId,
    poll: Duration,
    stop: &AtomicBool,
) -> bool {
    while sup.wait(id, poll).is_none() {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
    }
    true
}

/// Records the scripted demonstrations into `demos`; `false` (a failure logged) when they
/// could not be recorded or the user stopped the run.
fn record_demonstrations(
    opts: &DemoOptions,
    layout: &RunLayout,
    sup: &mut Supervisor,
    stop: &AtomicBool,
    demos: &Path,
    report: &mut ReportInput,
) -> anyhow::Result<bool> {
    let t = Instant::now();
    let id = sup.spawn(&layout.scene_demos(SPOT_DEMONSTRATIONS, opts.seed, demos))?;
    if !wait_unless_stopped(sup, id, Duration::from_millis(200), stop) {
        return Ok(false);
    }
    let exit = sup.exit_of(id).cloned();
    if !exit.as_ref().is_some_and(|e| e.clean()) {
        report.log.push(format!(
            "demonstrations failed ({}): {}",
            exit.map(|e| e.describe()).unwrap_or_default(),
            sup.log_text(id).lines().last().unwrap_or("")
        ));
        return Ok(false);
    }
    report.log.push(format!(
        "recorded {SPOT_DEMONSTRATIONS} demonstrations in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    Ok(true)
}

/// Trains the base policy on the demonstrations in `demos` into [`SPOT_POLICY`]; `None`
/// (a failure logged) when training failed or the user stopped the run.
fn train_on_the_spot(
    opts: &DemoOptions,
    layout: &RunLayout,
    sup: &mut Supervisor,
    stop: &AtomicBool,
    demos: &Path,
    report: &mut ReportInput,
) -> anyhow::Result<Option<PathBuf>> {
    let spot = PathBuf::from(SPOT_POLICY);
    let t = Instant::now();
    let epochs = opts.short.then_some(40);
    let id = sup.spawn(&layout.trainer_base(&demos.join(&layout.task), &spot, epochs))?;
    if !wait_unless_stopped(sup, id, Duration::from_millis(500), stop) {
        return Ok(None);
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
