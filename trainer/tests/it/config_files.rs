//! The configuration files in `trainer/` agree with the code: `trainer.toml` holds exactly the
//! built-in defaults it documents, and `real-robot.toml` is a valid configuration.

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
