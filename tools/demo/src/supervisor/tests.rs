//! The supervisor against real shell children: ordered stops, kills, logs, process groups.

use super::*;

/// A fresh folder for a test's logs, removed when the guard drops.
fn dir(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-sup-{tag}-"))
        .tempdir()
        .unwrap()
}

fn sh(name: &str, script: &str) -> ProcessSpec {
    ProcessSpec::new(name, "/bin/sh", &["-c", script])
}

fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

#[test]
fn a_child_that_handles_sigint_stops_cleanly_and_logs() {
    let d = dir("clean");
    let mut s = Supervisor::new(d.path()).unwrap();
    let id = s
        .spawn(&sh(
            "flusher",
            "trap 'echo flushed; exit 0' INT; echo ready; while :; do sleep 0.02; done",
        ))
        .unwrap();
    assert!(s.wait_for_log(id, "ready", Duration::from_secs(5), &|| false));
    let e = s.stop(id, Duration::from_secs(5)).unwrap();
    assert!(e.clean(), "{e:?}");
    assert!(s.log_text(id).contains("flushed"), "{:?}", s.log_text(id));
    assert!(!s.alive(id));
}

#[test]
fn a_child_ignoring_sigint_is_killed() {
    let d = dir("kill");
    let mut s = Supervisor::new(d.path()).unwrap();
    let id = s
        .spawn(&sh(
            "stubborn",
            "trap '' INT; echo ready; while :; do sleep 0.02; done",
        ))
        .unwrap();
    assert!(s.wait_for_log(id, "ready", Duration::from_secs(5), &|| false));
    let t = Instant::now();
    let e = s.stop(id, Duration::from_millis(300)).unwrap();
    assert!(e.killed, "{e:?}");
    assert!(t.elapsed() < Duration::from_secs(5));
    assert_eq!(s.running(), 0);
}

#[test]
fn grandchildren_do_not_outlive_a_stopped_child() {
    let d = dir("group");
    let mut s = Supervisor::new(d.path()).unwrap();
    let id = s
        .spawn(&sh(
            "parent",
            "sleep 30 & echo \"grandchild $!\"; trap 'exit 0' INT; while :; do sleep 0.02; done",
        ))
        .unwrap();
    assert!(s.wait_for_log(id, "grandchild ", Duration::from_secs(5), &|| false));
    let pid: i32 = s
        .log_text(id)
        .split_whitespace()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(pid_alive(pid));
    s.stop(id, Duration::from_secs(5)).unwrap();
    let end = Instant::now() + Duration::from_secs(2);
    while pid_alive(pid) && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
    }
    // A zombie reparented to init may linger briefly; it must at least not be running.
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    assert!(
        stat.is_empty() || stat.contains(") Z "),
        "grandchild still running: {stat}"
    );
}

#[test]
fn stop_all_goes_newest_first_and_reports_exits() {
    let d = dir("order");
    let mut s = Supervisor::new(d.path()).unwrap();
    let order = d.path().join("order");
    let script = |n: &str| {
        format!(
            "trap 'echo {n} >> {}; exit 0' INT; echo ready; while :; do sleep 0.02; done",
            order.display()
        )
    };
    let a = s.spawn(&sh("first", &script("first"))).unwrap();
    let b = s.spawn(&sh("second", &script("second"))).unwrap();
    assert!(s.wait_for_log(a, "ready", Duration::from_secs(5), &|| false));
    assert!(s.wait_for_log(b, "ready", Duration::from_secs(5), &|| false));
    let exits = s.stop_all(Duration::from_secs(5));
    assert_eq!(
        exits.iter().map(|e| e.name.as_str()).collect::<Vec<_>>(),
        ["second", "first"]
    );
    assert_eq!(std::fs::read_to_string(&order).unwrap(), "second\nfirst\n");
    assert_eq!(s.exited().len(), 2);
}

#[test]
fn a_missing_program_is_a_clear_error_and_an_early_exit_is_reaped() {
    let d = dir("missing");
    let mut s = Supervisor::new(d.path()).unwrap();
    let e = s
        .spawn(&ProcessSpec::new("ghost", "/nonexistent/ghost", &[]))
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("ghost: cannot start /nonexistent/ghost"),
        "{e}"
    );
    let id = s.spawn(&sh("quick", "exit 3")).unwrap();
    let exit = s.wait(id, Duration::from_secs(5)).unwrap();
    assert_eq!(exit.code, Some(3));
    assert!(!exit.clean());
}
