//! Every command line the demo builds for a child process parses with that program's own
//! command-line type, so a renamed or removed flag fails here and not in the middle of a run.

use clap::Parser;
use demo::stack::RunLayout;
use demo::supervisor::ProcessSpec;
use std::path::{Path, PathBuf};

fn layout() -> RunLayout {
    RunLayout {
        bin_dir: PathBuf::from("/opt/flowcorrect/bin"),
        run_dir: PathBuf::from("/var/run/flowcorrect/run-1"),
        prefix: "fc-demo-1".into(),
        port_offset: 700,
        nudge_port: 30_810,
        task: "pick-place".into(),
        trainer_config: None,
    }
}

/// Parses `spec` as program `P`, naming the process and the error when it does not.
fn parses<P: Parser>(spec: &ProcessSpec, program: &str) -> P {
    assert_eq!(
        spec.program.file_name().and_then(|n| n.to_str()),
        Some(program),
        "{}: runs {}",
        spec.name,
        spec.program.display()
    );
    let argv = std::iter::once(program.to_owned()).chain(spec.args.iter().cloned());
    P::try_parse_from(argv)
        .unwrap_or_else(|e| panic!("{}'s command line {:?}: {e}", spec.name, spec.args))
}

#[test]
fn the_simulator_and_the_loop_take_the_demos_command_lines() {
    let l = layout();
    let sim: ur_sim::cli::Args = parses(&l.ur_sim(), "ur-sim");
    assert_eq!(sim.port_offset, 700);
    assert!(sim.lock_memory);
    assert_eq!(sim.home_tcp.map(|v| v.len()), Some(6));
    for (simulated, config) in [
        (true, Some(Path::new("rt-loop/rt-loop.toml"))),
        (false, None),
    ] {
        let rt: rt_loop::app::Cli =
            parses(&l.rt_loop(3, "127.0.0.1", simulated, config), "rt-loop");
        assert_eq!(rt.service_prefix.as_deref(), Some("fc-demo-1"));
        assert_eq!(rt.episode, 3);
        assert_eq!(rt.config.as_deref(), config);
    }
}

#[test]
fn inference_and_the_trainer_take_the_demos_command_lines() {
    let l = layout();
    let policy = Path::new("policies/pick-place/base");
    let inf: inference::app::Args = parses(&l.inference(policy, 9), "inference");
    assert_eq!(
        (inf.service_prefix.as_str(), inf.seed, inf.policy.as_path()),
        ("fc-demo-1", 9, policy)
    );
    assert_eq!(inf.guard_distance_m, Some(demo::stack::GUARD_DISTANCE_M));
    let correct: trainer::cli::Cli = parses(
        &l.trainer_correct(policy, Path::new("a/v1"), "position:hard"),
        "trainer",
    );
    let trainer::cli::Command::Correct(args) = correct.command else {
        panic!("trainer_correct does not run `trainer correct`");
    };
    let config = args
        .config()
        .expect("the demo's `trainer correct` makes a valid config");
    assert_eq!(config.out, Path::new("a/v1"));
    // With a configuration file: its keys apply, the demo's paths still win.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("trainer.toml");
    std::fs::write(&file, "out = \"elsewhere\"\n[flow_edit]\nepochs = 7\n").unwrap();
    let configured = RunLayout {
        trainer_config: Some(file),
        ..l.clone()
    };
    let correct: trainer::cli::Cli = parses(
        &configured.trainer_correct(policy, Path::new("a/v1"), "position:hard"),
        "trainer",
    );
    let trainer::cli::Command::Correct(args) = correct.command else {
        panic!("trainer_correct does not run `trainer correct`");
    };
    let config = args.config().expect("a valid config with the file");
    assert_eq!(
        (config.out.as_path(), config.flow_edit.epochs),
        (Path::new("a/v1"), 7)
    );
    let base: trainer::cli::Cli = parses(
        &l.trainer_base(Path::new("demos/pick-place"), Path::new("spot"), Some(40)),
        "trainer",
    );
    assert!(matches!(base.command, trainer::cli::Command::Base(_)));
}

#[test]
fn the_simulated_clock_tools_and_the_keyboard_take_the_demos_command_lines() {
    let l = layout();
    let anchors: sim_eval::cli::SceneAnchorsArgs = parses(
        &l.scene_anchors(
            Path::new("policies/pick-place/base"),
            10,
            [0.0375, -0.8],
            4,
            Path::new("anchors"),
        ),
        "scene-anchors",
    );
    assert_eq!(
        (anchors.count, anchors.seed, anchors.exclude_near),
        (10, 4, Some(vec![0.0375, -0.8]))
    );
    let demos: sim_eval::cli::SceneDemosArgs =
        parses(&l.scene_demos(8, 2, Path::new("demos")), "scene-demos");
    assert_eq!(
        (
            demos.count,
            demos.seed,
            demos.task.as_str(),
            demos.spread.as_str(),
            demos.variety.as_str()
        ),
        (8, 2, "pick-place", "lattice", "steady")
    );
    let keys: nudge::cli::KeyboardArgs = parses(&l.nudge_keyboard(), "nudge-keyboard");
    assert_eq!(keys.to.port(), 30_810);
}
