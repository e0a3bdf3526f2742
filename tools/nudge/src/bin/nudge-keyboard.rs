//! Keyboard nudge tool: steer rt-loop's correction from a terminal (see `nudge::keyboard`
//! for the keys).

use std::time::{Duration, Instant};

use clap::Parser;
use nudge::cli::KeyboardArgs;
use nudge::keyboard::{KeyEffect, KeyStep, RawTerminal, apply_key};
use nudge::{DeviceState, NudgeSender};

fn main() -> anyhow::Result<()> {
    let cli = KeyboardArgs::parse();
    if !(cli.rate_hz.is_finite() && cli.rate_hz >= 1.0) {
        anyhow::bail!("--rate-hz must be at least 1");
    }
    let step = KeyStep {
        translation: cli.step_mm * 1e-3,
        rotation: cli.step_deg.to_radians(),
    };
    let mut sender = NudgeSender::open(cli.to, cli.key_file.as_deref())?;
    let mut state = DeviceState::default();
    eprintln!(
        "nudge-keyboard → {}\r\n  w/s a/d r/f: ±x ±y ±z   i/k j/l u/o: turn about x y z\r\n  space: hold/release correction   g: gripper close/open   c: clear gripper   0: origin   q: quit\r",
        cli.to
    );
    let term = RawTerminal::enter()?;
    let period = Duration::from_secs_f64(1.0 / cli.rate_hz);
    let mut next = Instant::now();
    loop {
        let wait = next.saturating_duration_since(Instant::now()).as_millis() as i32;
        if let Some(key) = term.key(wait)? {
            match apply_key(&mut state, key, &step) {
                KeyEffect::Quit => break,
                KeyEffect::Changed => {
                    let e = shm_types::pose::euler_xyz(&state.rotation);
                    eprint!(
                        "\r{} pos [{:+.3} {:+.3} {:+.3}] m  rot [{:+.1} {:+.1} {:+.1}]°  gripper {:?}      ",
                        if state.button { "HOLD" } else { "free" },
                        state.position.x,
                        state.position.y,
                        state.position.z,
                        e.x.to_degrees(),
                        e.y.to_degrees(),
                        e.z.to_degrees(),
                        state.gripper
                    );
                }
                KeyEffect::Ignored => {}
            }
        }
        if Instant::now() >= next {
            sender.send(&state)?;
            next += period;
        }
    }
    state.button = false;
    sender.send(&state)?;
    drop(term);
    eprintln!("\nnudge-keyboard: released and quit");
    Ok(())
}
