//! The configuration files in `trainer/` agree with the code: `trainer.toml` holds exactly the
//! built-in defaults it documents, and `real-robot.toml` is a valid configuration; and
//! `trainer base --task` takes the task names the episode files use.

use std::path::Path;
use trainer::policy::TrainerConfig;

fn file(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

#[test]
fn trainer_toml_documents_the_defaults() {
    let cfg = TrainerConfig::load(&file("trainer.toml")).unwrap();
    assert_eq!(cfg, TrainerConfig::default());
}

#[test]
fn real_robot_toml_is_valid() {
    let cfg = TrainerConfig::load(&file("real-robot.toml")).unwrap();
    assert_eq!(cfg.policy.hidden_dim, 512);
    assert_eq!(cfg.train, TrainerConfig::default().train);
}

#[test]
fn trainer_base_takes_the_task_names_of_the_episode_files() {
    use clap::Parser;
    use trainer::cli::{Cli, Command};
    for task in ["pick-place", "pouring", "cup-upright", "insertion"] {
        let cli = Cli::try_parse_from(["trainer", "base", "--task", task]).unwrap();
        match cli.command {
            Command::Base(a) => assert_eq!(a.task, task),
            other => panic!("parsed as {other:?}"),
        }
    }
    // The old short names never matched an episode's task: refused while parsing.
    for task in ["pour", "upright", "insert"] {
        let err = Cli::try_parse_from(["trainer", "base", "--task", task]).unwrap_err();
        assert!(err.to_string().contains("pouring"), "{err}");
    }
}

#[test]
fn a_negative_proprio_jitter_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jitter.toml");
    std::fs::write(&path, "[train]\nproprio_jitter = -0.05\n").unwrap();
    let err = TrainerConfig::load(&path).unwrap_err();
    let chain = format!("{err:#}");
    assert!(chain.contains("jitter.toml"), "{chain}");
    assert!(
        std::error::Error::source(&err)
            .map(|s| s.to_string().contains("proprio_jitter"))
            .unwrap_or(false),
        "{chain}"
    );
    std::fs::write(&path, "[train]\nproprio_jitter = 0.05\n").unwrap();
    let cfg = TrainerConfig::load(&path).unwrap();
    assert_eq!(cfg.train.proprio_jitter, 0.05);
}
