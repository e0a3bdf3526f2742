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

/// Writes `[train]` with `key = value` into `path` and checks that loading it fails with an
/// error naming the file, whose cause names the key.
fn assert_train_key_refused(path: &std::path::Path, key: &str, value: &str) {
    std::fs::write(path, format!("[train]\n{key} = {value}\n")).unwrap();
    let err = TrainerConfig::load(path).unwrap_err();
    let chain = format!("{err:#}");
    let file = path.file_name().unwrap().to_string_lossy();
    assert!(chain.contains(file.as_ref()), "{chain}");
    assert!(
        std::error::Error::source(&err)
            .map(|s| s.to_string().contains(key))
            .unwrap_or(false),
        "{key} = {value}: {chain}"
    );
}

#[test]
fn a_negative_proprio_jitter_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jitter.toml");
    assert_train_key_refused(&path, "proprio_jitter", "-0.05");
    std::fs::write(&path, "[train]\nproprio_jitter = 0.05\n").unwrap();
    let cfg = TrainerConfig::load(&path).unwrap();
    assert_eq!(cfg.train.proprio_jitter, 0.05);
}

#[test]
fn a_shift_augmentation_outside_its_range_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shift.toml");
    for bad in ["-0.01", "0.2", "nan"] {
        assert_train_key_refused(&path, "shift_augment", bad);
    }
    std::fs::write(&path, "[train]\nshift_augment = 0.04\n").unwrap();
    assert_eq!(
        TrainerConfig::load(&path).unwrap().train.shift_augment,
        0.04
    );
}
