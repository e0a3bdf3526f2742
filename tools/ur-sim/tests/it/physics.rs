//! The simulated controller without sockets: deterministic under a simulated clock, the servo
//! program emulated through its registers (as the evaluation drives it), and `ur-rtde`'s
//! control script handshake.

use rtde::script::{self, RegisterRange, ScriptParams, ScriptState};
use ur_sim::program::ur_rtde_cmd;
use ur_sim::sim::{CYCLE_NS, runtime_state};
use ur_sim::{SimConfig, UrSim, kinematics};

fn servo_sim(range: RegisterRange) -> UrSim {
    let mut sim = UrSim::new(SimConfig::default(), 0);
    let params = ScriptParams {
        registers: range,
        ..Default::default()
    };
    sim.load_script(&params.render())
        .expect("servo program starts");
    sim
}

/// Writes one cycle's command into the registers the way the client does.
fn command(sim: &mut UrSim, base: usize, counter: i32, target: &[f64; 6], active: bool) {
    let now = sim.now_ns();
    let r = &mut sim.registers;
    r.write_input_int(base + script::IN_INT_COMMAND as usize, active as i32, now);
    r.write_input_int(base + script::IN_INT_WATCHDOG as usize, counter, now);
    for (i, x) in target.iter().enumerate() {
        r.input_double[base + script::IN_DOUBLE_TARGET as usize + i] = *x;
    }
}

fn drive(seed_offset: f64) -> Vec<[f64; 6]> {
    let mut sim = servo_sim(RegisterRange::Upper);
    let p0 = sim.arm.tcp_pose();
    let mut out = Vec::new();
    let mut now = 0;
    for k in 0..300 {
        let mut p = p0;
        p[1] += 0.08 * (k as f64 * 0.008 / 2.4).min(1.0) + seed_offset;
        command(&mut sim, 24, k, &p, true);
        now += CYCLE_NS;
        assert_eq!(sim.step(now), 1);
        out.push(*sim.arm.q());
    }
    out
}

#[test]
fn simulated_clock_runs_are_identical() {
    let a = drive(0.0);
    let b = drive(0.0);
    assert_eq!(a, b, "two runs with the same inputs differ");
    let c = drive(1e-4);
    assert_ne!(a, c);
}

#[test]
fn servo_program_follows_its_registers_and_reports_state() {
    let mut sim = servo_sim(RegisterRange::Lower);
    assert_eq!(sim.runtime_state(), runtime_state::PLAYING);
    let p0 = sim.arm.tcp_pose();
    let mut target = p0;
    target[2] += 0.04;
    let mut now = 0;
    for k in 0..250 {
        let mut p = p0;
        p[2] += 0.04 * (k as f64 / 125.0).min(1.0);
        command(&mut sim, 0, k, &p, true);
        sim.registers.input_double[script::IN_DOUBLE_GRIPPER as usize] = 0.0;
        now += CYCLE_NS;
        sim.step(now);
    }
    assert_eq!(
        sim.registers.output_int[script::OUT_INT_STATE as usize],
        ScriptState::Servoing.to_register()
    );
    assert_eq!(
        sim.registers.output_int[script::OUT_INT_WATCHDOG_ECHO as usize],
        249
    );
    let (dp, _) = kinematics::pose_error(&sim.arm.tcp_pose(), &target);
    assert!(dp < 1e-3, "{dp}");
    // The gripper closed with finite speed: fully after about 0.6 s.
    assert_eq!(sim.arm.gripper_opening(), 0.0);
    assert_eq!(
        sim.registers.output_double[script::OUT_DOUBLE_GRIPPER as usize],
        0.0
    );
}

#[test]
fn ur_rtde_control_script_handshake_and_servoj() {
    let mut sim = UrSim::new(SimConfig::default(), 0);
    // The upload as ur-rtde builds it: the offset lands after the comment that ends its line.
    let text = "def rtde_control():\n    global reg_offset_float = # float register offset\n0\n    global reg_offset_int = # int register offset\n0\n  # ...\nend\n";
    sim.load_script(text).unwrap();
    let mut now = CYCLE_NS;
    sim.step(now);
    assert_eq!(sim.registers.output_int[0], 1, "ready for a command");
    // setWatchdog is a regular command: "done" (2) until the client clears the command.
    sim.registers
        .write_input_int(0, ur_rtde_cmd::SET_WATCHDOG, now);
    sim.registers.input_double[0] = 5.0;
    now += CYCLE_NS;
    sim.step(now);
    assert_eq!(sim.registers.output_int[0], 2);
    sim.registers.write_input_int(0, 0, now);
    // servoJ: real-time, ready again at once.
    let mut q = *sim.arm.q();
    q[0] += 0.001;
    sim.registers.write_input_int(0, ur_rtde_cmd::SERVOJ, now);
    sim.registers.input_double[..6].copy_from_slice(&q);
    sim.registers.input_double[8..11].copy_from_slice(&[0.008, 0.1, 300.0]);
    for _ in 0..20 {
        now += CYCLE_NS;
        sim.registers.write_input_int(0, ur_rtde_cmd::SERVOJ, now);
        sim.step(now);
    }
    assert_eq!(sim.registers.output_int[0], 1);
    assert!((sim.arm.q()[0] - q[0]).abs() < 2e-4);
    // No writes for longer than 1/5 Hz: the watchdog stops the program.
    now += 30 * CYCLE_NS;
    sim.step(now);
    assert_eq!(sim.runtime_state(), runtime_state::STOPPED);
}
