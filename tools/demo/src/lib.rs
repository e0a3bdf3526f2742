//! The main job: the whole FlowCorrect stack live on loopback — the UR10 controller
//! simulator, the tabletop scene, rt-loop at 125 Hz, inference, the trainer and the scripted
//! teacher — running the story ([`story`]): the base policy fails at a hard position, the
//! teacher nudges, the trainer trains an adapter, inference swaps it in while rt-loop runs,
//! and the next rollouts succeed. At the end it writes the report folder ([`crate::report`]).
//!
//! - [`supervisor`]: the children, each in its own process group; ordered stop, kill, logs.
//! - [`shm_cleanup`]: the run's unique iceoryx2 prefix and the removal of its services.
//! - [`stack`]: the command lines of the stack's processes.
//! - [`story`], [`world`]: the story and the live scene with the teacher.
//! - [`story_file`]: `report/story.json`, the story's outcome as one serde type.
//! - [`scene_service`]: the live scene on iceoryx2 (robot state in, point clouds out).
//! - [`report`], [`foxglove`]: the report folder and the Foxglove export of episodes.
//! - [`episode_join`]: one episode file per rollout from rt-loop's and inference's records.
//! - [`status`], [`telemetry_tap`]: the live status line.
//! - [`options`]: the command line.

pub mod episode_join;
pub mod foxglove;
pub mod host_stall;
pub mod options;
pub mod policy_setup;
pub mod reference_latency;
pub mod report;
pub mod scene_service;
pub mod shm_cleanup;
pub mod stack;
pub mod status;
pub mod story;
pub mod story_file;
pub mod supervisor;
pub mod telemetry_tap;
pub mod world;

use clap::Parser;
use options::{DemoOptions, TeacherKind};
use stack::RunLayout;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The folder of the stack's binaries when none is named: this executable's own (where cargo
/// puts every binary of the workspace), else `target/release`.
pub fn default_bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("target/release"))
}

fn confirm_real_robot(host: &str, config: Option<&Path>) -> bool {
    eprintln!("WARNING: --robot {host}: rt-loop will drive a REAL controller at {host}.");
    eprintln!(
        "  The safety envelope of {} applies (workspace box, speed and acceleration limits,",
        config
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "rt-loop's defaults".into())
    );
    eprintln!(
        "  largest correction). The point clouds come from the simulated tabletop scene, not"
    );
    eprintln!("  a camera. Keep the emergency stop in reach. Type `yes` to go on:");
    let mut line = String::new();
    std::io::stdin().read_line(&mut line).is_ok() && line.trim() == "yes"
}

/// Entry point of `flowcorrect-demo`.
pub fn main() -> ExitCode {
    let opts = DemoOptions::parse();
    match run(&opts) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("flowcorrect-demo: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(opts: &DemoOptions) -> anyhow::Result<ExitCode> {
    let t_all = Instant::now();
    let rt = policy::runtime::init().map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("onnx runtime: {}", rt.path.display());
    let layout = run_layout(opts);
    if opts.check {
        print_check(&layout);
        return Ok(ExitCode::SUCCESS);
    }
    let rt_config = opts.rt_config.clone().or_else(|| {
        let p = PathBuf::from("rt-loop/rt-loop.toml");
        p.is_file().then_some(p)
    });
    if let Some(host) = &opts.robot
        && !confirm_real_robot(host, rt_config.as_deref())
    {
        println!("flowcorrect-demo: not confirmed, nothing started");
        return Ok(ExitCode::SUCCESS);
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))?;
    }
    if let Some(to) = stack::set_aside_previous_run(&layout.run_dir)? {
        println!(
            "flowcorrect-demo: the previous run's files in {} moved to {}",
            layout.run_dir.display(),
            to.display()
        );
    }
    std::fs::create_dir_all(&layout.run_dir)?;
    let report_dir = layout.run_dir.join("report");
    let mut sup = supervisor::Supervisor::new(&layout.run_dir.join("logs"))?;
    let mut outcome = story::StoryOutcome::default();
    outcome.report.title = "FlowCorrect demo: run, nudge, learn, swap, succeed".into();
    outcome.report.recordings = Some(PathBuf::from("../recordings/episodes"));
    let missing_rollouts = missing_for_rollouts(opts, &layout, &mut outcome.report);
    let t = Instant::now();
    let policy = policy_setup::base_policy(opts, &layout, &mut sup, &stop, &mut outcome.report)?;
    outcome
        .report
        .timings
        .push(("base policy".into(), t.elapsed().as_secs_f64()));
    // Without the rollouts' binaries the base policy (when it could be trained) is as far as
    // the stack allows.
    if missing_rollouts.is_empty()
        && let Some(policy) = policy
    {
        let settings = story_settings(opts, &layout, rt_config, policy, &mut sup)?;
        run_live_story(&settings, &mut sup, &stop, &mut outcome)?;
    }
    println!();
    shut_down(&mut sup, &layout.prefix, &mut outcome.report);
    outcome
        .report
        .timings
        .push(("whole demo".into(), t_all.elapsed().as_secs_f64()));
    finish(&outcome, &report_dir, &stop, t_all)
}

/// The run's ports, names and folders: free simulator ports and a unique iceoryx2 prefix.
fn run_layout(opts: &DemoOptions) -> RunLayout {
    RunLayout {
        trainer_config: opts.trainer_config.clone(),
        ..RunLayout::fresh(
            opts.bin_dir.clone().unwrap_or_else(default_bin_dir),
            opts.out.clone(),
            "pick-place",
        )
    }
}

/// `--check`: the set-up is verified; names the stack's binaries not built yet.
fn print_check(layout: &RunLayout) {
    let missing = layout.missing_binaries();
    if missing.is_empty() {
        println!("flowcorrect-demo: set-up verified");
    } else {
        println!(
            "flowcorrect-demo: set-up verified; not built yet: {}",
            missing.join(", ")
        );
    }
}

/// The binaries the rollouts need that are not built; when some are, the report's log and
/// the console say so.
fn missing_for_rollouts(
    opts: &DemoOptions,
    layout: &RunLayout,
    report: &mut report::ReportInput,
) -> Vec<&'static str> {
    let mut needed = vec!["rt-loop", "inference", "trainer"];
    if opts.robot.is_none() {
        needed.insert(0, "ur-sim");
    }
    if opts.anchor_rollouts() > 0 {
        needed.push("scene-anchors");
    }
    let missing = layout.missing(&needed);
    if !missing.is_empty() {
        report.log.push(format!(
            "not run: the rollouts need {} (not built in {})",
            missing.join(", "),
            layout.bin_dir.display()
        ));
        println!(
            "flowcorrect-demo: cannot run the story, missing binaries: {}",
            missing.join(", ")
        );
    }
    missing
}

/// The story's settings from the command line; with the keyboard teacher it starts the
/// interactive nudge process first.
fn story_settings(
    opts: &DemoOptions,
    layout: &RunLayout,
    rt_config: Option<PathBuf>,
    policy: PathBuf,
    sup: &mut supervisor::Supervisor,
) -> anyhow::Result<story::StorySettings> {
    let keyboard = opts.teacher == TeacherKind::Keyboard;
    if keyboard {
        let mut spec = layout.nudge_keyboard();
        spec.interactive = true;
        sup.spawn(&spec)?;
        println!("flowcorrect-demo: nudge with the keyboard during the corrected rollouts");
    }
    Ok(story::StorySettings {
        layout: layout.clone(),
        policy,
        adapter: None,
        robot_host: opts.robot.clone().unwrap_or_else(|| "127.0.0.1".into()),
        simulated: opts.robot.is_none(),
        rt_config,
        rollouts: opts.rollouts_per_position(),
        after: opts.after_rollouts(),
        corrected: opts.corrected_rollouts(),
        anchors: opts.anchor_rollouts(),
        hard: opts.hard_xy(),
        easy: opts.easy_xy(),
        episode_s: opts.episode_s,
        seed: opts.seed,
        live_line: !opts.plain && !keyboard,
        scripted_teacher: !keyboard,
    })
}

/// Runs the story on the live scene; its outcome replaces `outcome`, with the report input
/// gathered so far (the base policy's) ahead of the story's own.
fn run_live_story(
    settings: &story::StorySettings,
    sup: &mut supervisor::Supervisor,
    stop: &Arc<AtomicBool>,
    outcome: &mut story::StoryOutcome,
) -> anyhow::Result<()> {
    let mut world = world::LiveWorld::new(
        tabletop::task::TaskKind::PickPlace,
        &settings.layout.prefix,
        std::net::SocketAddr::from(([127, 0, 0, 1], settings.layout.nudge_port)),
    );
    let report = std::mem::take(&mut outcome.report);
    *outcome = story::run_story(settings, sup, &mut world, stop)?;
    let story = std::mem::replace(&mut outcome.report, report);
    outcome.report.absorb(story);
    Ok(())
}

/// Shutdown: rt-loop (if any) first, then the rest, newest first; then the run's shared
/// memory. The report records the exits and the clean-up.
fn shut_down(sup: &mut supervisor::Supervisor, prefix: &str, report: &mut report::ReportInput) {
    for e in sup.stop_all(Duration::from_secs(5)) {
        if !e.clean() {
            println!("flowcorrect-demo: {}", e.describe());
        }
    }
    report.exits = sup.exited().iter().map(|e| e.describe()).collect();
    match shm_cleanup::remove_services(prefix) {
        Ok(c) => report.log.push(format!(
            "shared memory: {} dead nodes cleaned, {} services of this run removed{}",
            c.dead_nodes,
            c.removed.len(),
            if c.failed.is_empty() {
                String::new()
            } else {
                format!(", {} could not be removed", c.failed.len())
            }
        )),
        Err(e) => report
            .log
            .push(format!("shared memory clean-up failed: {e}")),
    }
}

/// Writes the report and `story.json`, says how the story ended and gives the exit code.
fn finish(
    outcome: &story::StoryOutcome,
    report_dir: &Path,
    stop: &AtomicBool,
    t_all: Instant,
) -> anyhow::Result<ExitCode> {
    let files = crate::report::write_report(report_dir, &outcome.report)?;
    story_file::StoryFile::of(
        outcome,
        stop.load(Ordering::Relaxed),
        t_all.elapsed().as_secs_f64(),
    )
    .write(&report_dir.join("story.json"))?;
    println!("flowcorrect-demo: report in {}", files.summary.display());
    for l in &outcome.report.log {
        println!("  {l}");
    }
    if stop.load(Ordering::Relaxed) {
        println!("flowcorrect-demo: stopped by the user; everything shut down");
        return Ok(ExitCode::from(130));
    }
    match (&outcome.facts.failure, outcome.facts.complete) {
        (_, true) => println!(
            "flowcorrect-demo: story complete in {:.0} s",
            t_all.elapsed().as_secs_f64()
        ),
        (Some(why), false) => println!(
            "flowcorrect-demo: story incomplete after {:.0} s: {why}",
            t_all.elapsed().as_secs_f64()
        ),
        (None, false) => println!(
            "flowcorrect-demo: story incomplete after {:.0} s (see the report)",
            t_all.elapsed().as_secs_f64()
        ),
    }
    // A story that did not run to its end is no success, even with its report written.
    Ok(if outcome.facts.complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
