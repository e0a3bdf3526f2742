//! Stage 1's anchor weight: a fixed share of the corrections' by default, as given otherwise,
//! and off with `use_anchors = false`; and the `trainer correct` command line, whose flags
//! override single keys of the configuration and leave the rest at its defaults.

use clap::Parser;
use std::path::Path;
use trainer::cli::{Cli, Command, CorrectArgs};
use trainer::flowcorrect::config::{
    ANCHOR_SHARE, CorrectConfigError, FlowCorrectConfig, FlowEditSettings, balanced_anchor_weight,
};

/// `trainer correct --data d --base b --out o EXTRA…` as parsed.
fn parse(extra: &[&str]) -> CorrectArgs {
    let mut argv = vec![
        "trainer", "correct", "--data", "d", "--base", "b", "--out", "o",
    ];
    argv.extend_from_slice(extra);
    match Cli::try_parse_from(argv).unwrap().command {
        Command::Correct(a) => *a,
        other => panic!("parsed as {other:?}"),
    }
}

fn folders() -> FlowCorrectConfig {
    FlowCorrectConfig::new(Path::new("d"), Path::new("b"), Path::new("o"))
}

#[test]
fn anchors_weigh_a_fifth_of_the_corrections_in_total_by_default() {
    assert_eq!(ANCHOR_SHARE, 0.2);
    assert!((balanced_anchor_weight(30, 120) - 0.05).abs() < 1e-15);
    assert!((balanced_anchor_weight(30, 10) - 0.6).abs() < 1e-15);
    // Few anchors: an anchor never outweighs a correction.
    assert_eq!(balanced_anchor_weight(30, 2), 1.0);
    assert_eq!(balanced_anchor_weight(30, 0), 1.0);
    let cfg = folders().training(10, 30, 120);
    let total_anchor = 120.0 * cfg.flow_edit.anchor_weight;
    assert!((total_anchor - 0.2 * 30.0).abs() < 1e-12, "{total_anchor}");
}

#[test]
fn a_given_anchor_weight_is_kept_and_no_anchors_turns_them_off() {
    let given = FlowCorrectConfig {
        flow_edit: FlowEditSettings {
            anchor_weight: Some(0.5),
            ..FlowEditSettings::default()
        },
        ..folders()
    };
    assert_eq!(given.training(10, 30, 120).flow_edit.anchor_weight, 0.5);
    assert_eq!(folders().flow_edit.anchor_weight, None);
    let off = FlowCorrectConfig {
        use_anchors: false,
        ..folders()
    };
    assert!(!off.training(10, 30, 120).use_anchors);
}

#[test]
fn the_command_line_without_flags_runs_the_defaults() {
    let cfg = parse(&[]).config().unwrap();
    assert_eq!(cfg, folders());
    // What `trainer correct` has always run with.
    let t = cfg.training(4, 30, 120);
    assert_eq!(
        (t.flow_edit.rank, t.flow_edit.scale, t.flow_edit.epochs),
        (4, 1.0, 200)
    );
    assert_eq!(t.flow_edit.adam.lr, 1e-2);
    assert_eq!((t.flow_edit.batch_size, t.flow_edit.seed), (0, 0));
    assert_eq!((t.gate.epochs, t.gate.lambda, t.gate.seed), (300, 0.1, 1));
    assert_eq!(t.gate.adam.lr, 1e-2);
    assert!(t.gate.balance_classes && t.use_gate && t.use_anchors);
    assert_eq!(t.gate_threshold, 0.5);
    assert_eq!((cfg.threads, cfg.trunk_batch), (1, 0));
    assert!(!cfg.resume && !cfg.announce && cfg.service_prefix.is_empty());
    assert_eq!(cfg.progress, None);
}

#[test]
fn flags_override_their_keys() {
    let cfg = parse(&[
        "--anchor-weight",
        "0.5",
        "--no-anchors",
        "--no-gate",
        "--lr",
        "0.003",
        "--epochs",
        "7",
        "--gate-epochs",
        "9",
        "--task",
        "pour",
        "--seed",
        "3",
        "--trunk-batch",
        "16",
    ])
    .config()
    .unwrap();
    assert_eq!(cfg.flow_edit.anchor_weight, Some(0.5));
    assert!(!cfg.use_anchors && !cfg.use_gate);
    assert_eq!((cfg.flow_edit.lr, cfg.flow_edit.epochs), (0.003, 7));
    assert_eq!(cfg.gate.epochs, 9);
    assert_eq!(cfg.selection.tasks, vec!["pour".to_string()]);
    assert_eq!((cfg.seed, cfg.trunk_batch), (3, 16));
    assert_eq!(cfg.training(4, 1, 1).gate.seed, 4);
}

#[test]
fn a_configuration_file_is_read_and_flags_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("correct.toml");
    std::fs::write(
        &file,
        "data = \"episodes\"\nbase = \"base\"\nout = \"adapter\"\n\
         [flow_edit]\nepochs = 12\nlr = 0.005\n[gate]\nthreshold = 0.6\n",
    )
    .unwrap();
    let file_arg = file.to_str().unwrap();
    let cli =
        Cli::try_parse_from(["trainer", "correct", "--config", file_arg, "--epochs", "3"]).unwrap();
    let Command::Correct(args) = cli.command else {
        panic!("not `correct`");
    };
    let cfg = args.config().unwrap();
    assert_eq!(cfg.data, Path::new("episodes"));
    assert_eq!((cfg.flow_edit.epochs, cfg.flow_edit.lr), (3, 0.005));
    assert_eq!(cfg.gate.threshold, 0.6);
    assert_eq!(cfg.gate.epochs, 300);

    // The defaults written out read back as the defaults.
    let defaults = FlowCorrectConfig::default();
    let back = FlowCorrectConfig::from_toml(&defaults.to_toml().unwrap(), &file).unwrap();
    assert_eq!(back, defaults);
}

#[test]
fn bad_configurations_are_refused_with_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, "[flow_edit]\nlearning_rate = 0.1\n").unwrap();
    let err = FlowCorrectConfig::load(&file).unwrap_err();
    assert!(matches!(err, CorrectConfigError::Parse { .. }), "{err:?}");
    assert!(err.to_string().contains("bad.toml"), "{err}");
    let missing = FlowCorrectConfig::load(&dir.path().join("absent.toml")).unwrap_err();
    assert!(
        matches!(missing, CorrectConfigError::Read { .. }),
        "{missing:?}"
    );

    let err = FlowCorrectConfig::default().validate().unwrap_err();
    assert!(
        matches!(err, CorrectConfigError::MissingFolder { key: "data" }),
        "{err:?}"
    );
    let mut cfg = folders();
    cfg.flow_edit.lr = -1.0;
    let err = cfg.validate().unwrap_err();
    assert!(err.to_string().contains("flow_edit.lr"), "{err}");
    let err = parse(&["--rank", "0"]).config().unwrap_err();
    assert!(err.to_string().contains("flow_edit.rank"), "{err}");
}
