//! The simulator driven by the real `ur-rtde` client (pip `ur-rtde==1.6.5`, from the project's
//! `.venv`): receive, IO, servoJ / servoL loops and the RTDE watchdog.
//!
//! `ur-rtde` always uses the standard ports, so each test binds the simulator to its own
//! loopback address (127.x.y.z). Tests skip with a message only when `.venv/bin/python` is
//! absent; a Python without `ur-rtde` is a failure.

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use integration_tests::workspace_root;
use ur_sim::{ServerConfig, UrSimServer, kinematics};

fn python() -> Option<PathBuf> {
    let p = workspace_root().join(".venv/bin/python");
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED: {} is absent (run tools/setup.sh to install ur-rtde)",
            p.display()
        );
        None
    }
}

static NEXT: AtomicU32 = AtomicU32::new(0);

/// A simulator on a loopback address of its own, with the standard ports.
fn start_sim() -> (UrSimServer, String) {
    let pid = std::process::id();
    for _ in 0..50 {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos();
        let k = NEXT.fetch_add(1, Ordering::Relaxed).wrapping_add(nanos);
        let ip = Ipv4Addr::new(
            127,
            1 + (pid % 250) as u8,
            (k >> 8) as u8,
            2 + (k % 250) as u8,
        );
        let cfg = ServerConfig::with_port_offset(IpAddr::V4(ip), 0);
        if let Ok(s) = UrSimServer::start(cfg) {
            return (s, ip.to_string());
        }
    }
    panic!("no free loopback address for the simulator");
}

fn run_py(py: &PathBuf, script: &str, host: &str) -> String {
    let path = workspace_root().join("tests/python").join(script);
    let out = Command::new(py)
        .arg(&path)
        .arg(host)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{script} failed ({}):\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout.lines().last().unwrap_or("").to_string()
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("bad JSON from the script ({e}): {s}"))
}

fn vec6(v: &serde_json::Value) -> [f64; 6] {
    let a = v.as_array().expect("array");
    std::array::from_fn(|i| a[i].as_f64().expect("number"))
}

#[test]
fn receive_interface_reads_joints_pose_and_timestamp_at_125_hz() {
    let _serial = integration_tests::one_at_a_time();
    let Some(py) = python() else { return };
    let (_sim, host) = start_sim();
    let v = json(&run_py(&py, "ur_rtde_receive.py", &host));
    let stamps: Vec<f64> = v["stamps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    // One second of polling sees most 8 ms packages (a Python process may stall for some;
    // never more than the 125 the controller sent), and the usual step is one cycle.
    assert!(
        stamps.len() >= 60 && stamps.len() <= 130,
        "{} distinct timestamps in 1 s",
        stamps.len()
    );
    let mut steps: Vec<f64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    assert!(
        (steps[steps.len() / 2] - 0.008).abs() < 1e-9,
        "median timestamp step {} s",
        steps[steps.len() / 2]
    );
    for w in stamps.windows(2) {
        let d = w[1] - w[0];
        let k = (d / 0.008).round();
        assert!(
            k >= 1.0 && (d - k * 0.008).abs() < 1e-9,
            "timestamp step {d}"
        );
    }
    let span = stamps.last().unwrap() - stamps[0];
    assert!(
        (0.5..1.1).contains(&span),
        "timestamps span {span} s in 1 s of wall time"
    );
    for p in v["pairs"].as_array().unwrap() {
        let q = vec6(&p[0]);
        let pose = vec6(&p[1]);
        let (dp, dr) = kinematics::pose_error(&kinematics::forward(&q), &pose);
        assert!(
            dp < 1e-9 && dr < 1e-9,
            "actual_TCP_pose is not FK(actual_q): {dp} m {dr} rad"
        );
    }
    assert_eq!(v["robot_mode"].as_i64(), Some(7));
    assert_eq!(v["safety_mode"].as_i64(), Some(1));
    assert_eq!(v["runtime_state"].as_i64(), Some(1));
}

#[test]
fn io_interface_sets_registers() {
    let _serial = integration_tests::one_at_a_time();
    let Some(py) = python() else { return };
    let (sim, host) = start_sim();
    assert_eq!(run_py(&py, "ur_rtde_io.py", &host), "done");
    // The simulator's session thread applies the last writes shortly after the script ends.
    let read = || {
        sim.with_sim(|s| {
            (
                s.registers.input_int[18],
                s.registers.input_double[19],
                s.registers.standard_digital_out & (1 << 3),
            )
        })
    };
    let want = (4242, 1.5, 1 << 3);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while read() != want && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(read(), want);
}

#[test]
fn control_interface_servoj_and_servol_loops_reach_the_commanded_targets() {
    let _serial = integration_tests::one_at_a_time();
    let Some(py) = python() else { return };
    let (sim, host) = start_sim();
    let v = json(&run_py(&py, "ur_rtde_servo.py", &host));
    assert_eq!(v["running"], serde_json::Value::Bool(true));
    let (goal, reached) = (vec6(&v["servoj_goal"]), vec6(&v["servoj_reached"]));
    for j in 0..6 {
        assert!(
            (goal[j] - reached[j]).abs() < 1e-3,
            "servoJ joint {j}: {} vs {}",
            goal[j],
            reached[j]
        );
    }
    let (goal, reached) = (vec6(&v["servol_goal"]), vec6(&v["servol_reached"]));
    let (dp, dr) = kinematics::pose_error(&goal, &reached);
    assert!(
        dp < 1e-3 && dr < 1e-3,
        "servoL: {dp} m {dr} rad from the commanded pose"
    );
    assert_eq!(v["protective"], serde_json::Value::Bool(false));
    assert_eq!(v["running_after_stop"], serde_json::Value::Bool(false));
    assert!(!sim.with_sim(|s| s.program_running()));
}

#[test]
fn rtde_watchdog_that_is_not_kicked_stops_the_robot() {
    let _serial = integration_tests::one_at_a_time();
    let Some(py) = python() else { return };
    let (sim, host) = start_sim();
    let v = json(&run_py(&py, "ur_rtde_watchdog.py", &host));
    assert_eq!(v["running_while_kicked"], serde_json::Value::Bool(true));
    // The servo loop's target moves joint 0 by 0.124 rad; the arm follows within its lag.
    assert!(
        v["moved_before"].as_f64().unwrap() > 0.05,
        "the servo loop moved joint 0 by only {} rad",
        v["moved_before"]
    );
    assert_eq!(v["running_after"], serde_json::Value::Bool(false));
    assert_eq!(v["runtime_state_after"].as_i64(), Some(1));
    let qd = vec6(&v["qd_after"]);
    assert!(
        qd.iter().all(|x| x.abs() < 1e-9),
        "robot still moving: {qd:?}"
    );
    assert!(!sim.with_sim(|s| s.arm.moving()));
}
