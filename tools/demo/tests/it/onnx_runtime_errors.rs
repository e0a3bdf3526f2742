//! A missing or wrong ONNX Runtime library gives one clear error line naming the fix, not a
//! panic with a backtrace.

use std::process::Command;

fn run_with_library(path: &str) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_flowcorrect-demo"))
        .arg("--check")
        .env("ORT_DYLIB_PATH", path)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run flowcorrect-demo");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn assert_one_clear_line(stderr: &str) {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{stderr}");
    assert!(
        lines[0].contains("tools/setup.sh"),
        "the line must name the fix: {}",
        lines[0]
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn missing_library_is_one_clear_line() {
    let (ok, stderr) = run_with_library("/nonexistent/libonnxruntime.so.1.31.1");
    assert!(!ok);
    assert_one_clear_line(&stderr);
    assert!(
        stderr.contains("/nonexistent/libonnxruntime.so.1.31.1"),
        "{stderr}"
    );
}

#[test]
fn wrong_library_is_one_clear_line() {
    // A real shared library that is not ONNX Runtime.
    let not_ort = [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
        "/lib64/libm.so.6",
    ]
    .into_iter()
    .find(|p| std::path::Path::new(p).exists());
    let Some(path) = not_ort else {
        eprintln!("skipped: no libm.so.6 at the usual places to stand in for a wrong library");
        return;
    };
    let (ok, stderr) = run_with_library(path);
    assert!(!ok);
    assert_one_clear_line(&stderr);
}
