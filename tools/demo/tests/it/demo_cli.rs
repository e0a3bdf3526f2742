//! The demo without the stack's binaries: it says what is missing, still writes the report
//! folder with an honest summary, removes its shared-memory services and exits 1 (the story
//! did not run).

use std::process::Command;

#[test]
fn without_the_stack_it_reports_what_did_not_run() {
    let tmp = tempfile::tempdir().unwrap();
    let tmp = tmp.path();
    let bins = tmp.join("no-binaries");
    std::fs::create_dir_all(&bins).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_flowcorrect-demo"))
        .args(["--plain", "--bin-dir"])
        .arg(&bins)
        .arg("--out")
        .arg(tmp.join("run"))
        .output()
        .expect("run flowcorrect-demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("missing binaries: ur-sim, rt-loop, inference, trainer"),
        "{stdout}"
    );
    let md = std::fs::read_to_string(tmp.join("run/report/summary.md")).unwrap();
    assert!(md.contains("not run: the rollouts need ur-sim"), "{md}");
    assert!(
        md.contains("training one needs scene-demos, trainer"),
        "{md}"
    );
    assert!(md.contains("shared memory:"), "{md}");
    let story = std::fs::read_to_string(tmp.join("run/report/story.json")).unwrap();
    assert!(story.contains("\"complete\": false"), "{story}");
}

#[test]
fn check_lists_what_is_not_built() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_flowcorrect-demo"))
        .args(["--check", "--bin-dir"])
        .arg(tmp.path())
        .output()
        .expect("run flowcorrect-demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(
        stdout.contains("set-up verified; not built yet: ur-sim"),
        "{stdout}"
    );
}
