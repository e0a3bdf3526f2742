//! The dashboard server (29999) of a CB3: a greeting line, then one reply line per command.
//! [`reply`] is the sans-IO part; [`serve`] runs it on a socket.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;

use super::arm::safety_mode;
use super::server::Shared;
use super::sim::UrSim;

/// The line a CB3 dashboard greets with.
pub const GREETING: &str = "Connected: Universal Robots Dashboard Server";

fn robot_mode_name(m: i32) -> &'static str {
    match m {
        -1 => "NO_CONTROLLER",
        0 => "DISCONNECTED",
        1 => "CONFIRM_SAFETY",
        2 => "BOOTING",
        3 => "POWER_OFF",
        4 => "POWER_ON",
        5 => "IDLE",
        6 => "BACKDRIVE",
        7 => "RUNNING",
        _ => "UNKNOWN",
    }
}

fn safety_mode_name(m: i32) -> &'static str {
    match m {
        1 => "NORMAL",
        2 => "REDUCED",
        3 => "PROTECTIVE_STOP",
        4 => "RECOVERY",
        5 => "SAFEGUARD_STOP",
        6 => "SYSTEM_EMERGENCY_STOP",
        7 => "ROBOT_EMERGENCY_STOP",
        8 => "VIOLATION",
        9 => "FAULT",
        _ => "UNKNOWN",
    }
}

/// The reply line (without newline) to one command; `None` means close the connection.
pub fn reply(cmd: &str, sim: &mut UrSim) -> Option<String> {
    let cmd = cmd.trim();
    let v = sim.config().version;
    Some(match cmd {
        "quit" => return None,
        "power on" => {
            sim.arm.power_on();
            "Powering on".into()
        }
        "power off" => {
            sim.stop_program();
            sim.arm.power_off();
            "Powering off".into()
        }
        "brake release" => {
            sim.arm.brake_release();
            "Brake releasing".into()
        }
        "play" => match sim.play() {
            Ok(()) => "Starting program".into(),
            Err(_) => "Failed to execute: play".into(),
        },
        "stop" => {
            if sim.stop_program() {
                "Stopped".into()
            } else {
                "Failed to execute: stop".into()
            }
        }
        "pause" => "Failed to execute: pause".into(),
        "robotmode" => format!("Robotmode: {}", robot_mode_name(sim.arm.robot_mode())),
        "safetymode" => format!("Safetymode: {}", safety_mode_name(sim.arm.safety_mode())),
        "unlock protective stop" => {
            if sim.arm.safety_mode() != safety_mode::PROTECTIVE_STOP || sim.unlock_protective_stop()
            {
                "Protective stop releasing".into()
            } else {
                "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking".into()
            }
        }
        // The simulator's own commands, no real controller's: faults a test injects the way
        // a safety input or a person at the teach pendant would.
        "sim protective stop" => {
            sim.trigger_protective_stop();
            "Protective stop triggered".into()
        }
        "sim emergency stop" => {
            sim.press_emergency_stop();
            "Emergency stop pressed".into()
        }
        "sim release emergency stop" => {
            sim.arm.release_emergency_stop();
            "Emergency stop released".into()
        }
        "close safety popup" => "closing safety popup".into(),
        "close popup" => "closing popup".into(),
        "PolyscopeVersion" => format!(
            "URSoftware {}.{}.{}.{} (Mar 22 2021)",
            v.major, v.minor, v.bugfix, v.build
        ),
        "running" => format!("Program running: {}", sim.program_running()),
        "programState" => match sim.program() {
            Some(p) => format!("PLAYING {}", p.name()),
            None => "STOPPED <unnamed>".into(),
        },
        "isProgramSaved" => "true <unnamed>".into(),
        "get loaded program" => "No program loaded".into(),
        "shutdown" => {
            sim.stop_program();
            sim.arm.power_off();
            "Shutting down".into()
        }
        c if c.starts_with("popup ") => "showing popup".into(),
        c if c.starts_with("load ") => format!("File not found: {}", &c[5..]),
        c => format!("could not understand: '{c}'"),
    })
}

/// Serves one dashboard connection until `quit`, a closed socket, or the server stops.
pub(crate) fn serve(stream: TcpStream, shared: &Shared) {
    let Ok(mut out) = stream.try_clone() else {
        return;
    };
    if writeln!(out, "{GREETING}").is_err() {
        return;
    }
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    while !shared.stopping() {
        match reader.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if !line.ends_with('\n') => continue,
            Ok(_) => {}
            // A timeout keeps what was read of the line so far; read on.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(_) => return,
        }
        let r = reply(&line, &mut shared.lock().sim);
        line.clear();
        match r {
            Some(r) => {
                if writeln!(out, "{r}").is_err() {
                    return;
                }
            }
            None => {
                let _ = writeln!(out, "Disconnected");
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::robot_mode;
    use crate::sim::SimConfig;

    #[test]
    fn power_brake_and_modes() {
        let mut cfg = SimConfig::default();
        cfg.arm.start_running = false;
        let mut sim = UrSim::new(cfg, 0);
        assert_eq!(
            reply("robotmode", &mut sim).unwrap(),
            "Robotmode: POWER_OFF"
        );
        reply("power on", &mut sim);
        assert_eq!(sim.arm.robot_mode(), robot_mode::IDLE);
        reply("brake release\n", &mut sim);
        assert_eq!(reply("robotmode", &mut sim).unwrap(), "Robotmode: RUNNING");
        assert_eq!(reply("safetymode", &mut sim).unwrap(), "Safetymode: NORMAL");
        assert!(
            reply("PolyscopeVersion", &mut sim)
                .unwrap()
                .starts_with("URSoftware 3.15.")
        );
        assert_eq!(reply("stop", &mut sim).unwrap(), "Failed to execute: stop");
        assert!(reply("quit", &mut sim).is_none());
    }
}
