//! `trainer correct` killed (SIGKILL) at every step of writing its adapter package, over a
//! package it is replacing (`--resume`): the adapter's folder holds a whole package after every
//! kill — the old version before the swap, the new one from the swap on — which loads and
//! passes inference's adapter check, and the next run cleans up what the killed one left.

use crate::flowcorrect_end_to_end::base_and_episodes;
use policy::adapter_check::{DEFAULT_MAX_PROBE_VELOCITY, load_adapter};
use policy::kill_point::{KILL_AT_ENV, PACKAGE_POINTS};
use policy::package::{AdapterPackage, PolicyPackage};
use policy::runner::PolicyRunner;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::Command;

/// Runs `trainer correct` (a short training) into `out`, dying at `kill_at` if given.
fn correct(
    data: &Path,
    base: &Path,
    out: &Path,
    resume: bool,
    kill_at: Option<&str>,
) -> std::process::ExitStatus {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_trainer"));
    cmd.args(["correct", "--epochs", "3", "--gate-epochs", "3", "--data"])
        .arg(data)
        .arg("--base")
        .arg(base)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    if resume {
        cmd.arg("--resume");
    }
    match kill_at {
        Some(p) => cmd.env(KILL_AT_ENV, p),
        None => cmd.env_remove(KILL_AT_ENV),
    };
    cmd.status().expect("start the trainer")
}

#[test]
fn a_trainer_killed_at_any_step_of_the_export_leaves_a_whole_package() {
    policy::runtime::init().unwrap();
    let tmp = tempfile::Builder::new()
        .prefix("fc-kill-points-")
        .tempdir()
        .unwrap();
    let root = tmp.path();
    let (base, data) = base_and_episodes(root);
    let out = root.join("adapter");
    assert!(correct(&data, &base, &out, false, None).success());
    let policy = PolicyPackage::load(&base).unwrap();
    let mut probe = PolicyRunner::new(&policy, 1).unwrap();
    let mut version = AdapterPackage::load(&out).unwrap().manifest.version;
    assert_eq!(version, 1);

    let swapped = PACKAGE_POINTS
        .iter()
        .position(|p| *p == "package:swapped")
        .unwrap();
    for (i, point) in PACKAGE_POINTS
        .iter()
        .chain(["trainer:written"].iter())
        .enumerate()
    {
        let status = correct(&data, &base, &out, true, Some(point));
        assert_eq!(status.signal(), Some(libc::SIGKILL), "{point}: {status}");
        let pkg = AdapterPackage::load(&out)
            .unwrap_or_else(|e| panic!("killed at {point}: no whole package at the path: {e}"));
        let expected = if i >= swapped { version + 1 } else { version };
        assert_eq!(pkg.manifest.version, expected, "killed at {point}");
        load_adapter(&out, &policy, &mut probe, 1, DEFAULT_MAX_PROBE_VELOCITY)
            .unwrap_or_else(|e| panic!("killed at {point}: the package fails the check: {e}"));
        version = pkg.manifest.version;
        println!("killed at {point}: version {version} at the path, whole");
    }
    // A run that finishes removes what the killed writers left beside the package.
    assert!(correct(&data, &base, &out, true, None).success());
    let left: Vec<String> = std::fs::read_dir(root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".adapter.tmp-"))
        .collect();
    assert!(left.is_empty(), "left beside the package: {left:?}");
}
