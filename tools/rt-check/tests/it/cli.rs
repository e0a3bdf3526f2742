//! The command line: exit codes, JSON, and `--units`.

use std::path::PathBuf;
use std::process::Command;

fn rt_check() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rt-check"))
}

#[test]
fn warnings_exit_0_strict_exits_1() {
    let out = rt_check().output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("summary: "), "{text}");
    // This machine's kernel is not PREEMPT_RT (this_machine.rs checks that it is so), so
    // --strict has at least that warning to fail on.
    if !std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|s| s.trim() == "1") {
        let out = rt_check().arg("--strict").output().unwrap();
        assert_eq!(out.status.code(), Some(1));
    }
}

#[test]
fn json_parses() {
    let out = rt_check().args(["--json", "--cpu", "0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["loop_cpu"], 0);
    assert_eq!(v["findings"].as_array().unwrap().len(), 12);
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        &["--priority", "0"][..],
        &["--priority", "100"],
        &["--cpu", "x"],
        &["--no-such-flag"],
        &["--cpus", "0-3"],
        &["--units", "x", "--cpus", "3-1"],
    ] {
        let out = rt_check().args(args).output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn units_flag_writes_the_reference_files() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rt-check-units");
    std::fs::remove_dir_all(&dir).ok();
    let out = rt_check()
        .args(["--units"])
        .arg(&dir)
        .args(["--cpus", "0-3", "--cpu", "3"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in rt_check::units::generate(&rt_check::units::UnitOptions::reference()).unwrap() {
        assert_eq!(
            std::fs::read_to_string(dir.join(f.name)).unwrap(),
            f.text,
            "{}",
            f.name
        );
    }
    // A loop CPU outside the CPUs is refused as a usage error, with nothing written.
    let bad = dir.join("bad");
    let out = rt_check()
        .args(["--units"])
        .arg(&bad)
        .args(["--cpus", "0-3", "--cpu", "9"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!bad.exists());
    std::fs::remove_dir_all(&dir).ok();
}
