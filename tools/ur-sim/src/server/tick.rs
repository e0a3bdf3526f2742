//! The controller's 125 Hz thread: one simulator cycle, the trace, the text messages and the
//! state packages to every started connection, and each connection's command timing.

use std::io::Write;
use std::net::Shutdown;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rtde::messages::{MESSAGE_ERROR, MESSAGE_INFO, encode};
use shm_types::clock::monotonic_now_ns;

use super::Shared;
use crate::command_timing::{CommandTiming, CommandTimingStats};
use crate::sim::{CYCLE_NS, UrSim};
use crate::trace::{TraceRecord, TraceWriter};

/// A controller cycle later than this (wake-up or lock), ms, is reported on stderr.
const LATE_TICK_MS: f64 = 20.0;

/// Appends this cycle to the trace, with the commands it took (`commands`, asked only when
/// tracing); on a write error says so once and stops tracing.
fn record_cycle(trace: &mut Option<TraceWriter>, sim: &UrSim, commands: impl FnOnce() -> u64) {
    let Some(w) = trace.as_mut() else {
        return;
    };
    let commands = commands();
    let r = TraceRecord {
        wall_ns: monotonic_now_ns(),
        tcp: sim.arm.tcp_pose(),
        robot_mode: sim.arm.robot_mode(),
        safety_mode: sim.arm.safety_mode(),
        program_running: sim.program_running(),
        moving: sim.arm.moving(),
        commands: Some(u8::try_from(commands).unwrap_or(u8::MAX)),
    };
    if let Err(e) = w.push(&r) {
        eprintln!("ur-sim: trace stopped: {e}");
        *trace = None;
    }
}

/// The controller's cycle: every `period_ns` of host time (8 ms of controller time), one
/// simulator cycle, then the state packages.
pub(super) fn tick(s: Arc<Shared>, mut trace: Option<TraceWriter>, period_ns: f64) {
    let mut buf = vec![0u8; rtde::wire::MAX_PACKAGE_LEN];
    // Cycle k is due at origin + k·period (fractional nanoseconds kept, so a ppm offset
    // accumulates as a real crystal's does).
    let mut origin = monotonic_now_ns();
    let mut k = 1u64;
    let due = |origin: u64, k: u64| origin + (k as f64 * period_ns) as u64;
    while !s.stop.load(Ordering::Acquire) {
        let now = monotonic_now_ns();
        let next = due(origin, k);
        if now < next {
            std::thread::sleep(Duration::from_nanos(next - now));
            continue;
        }
        // A cycle this late leaves rt-loop's state watchdog (50 ms by default) close to firing:
        // say so, and whether the wake-up or the lock was late, so a stall can be placed.
        let late_ms = (now - next) as f64 / 1e6;
        k += 1;
        if due(origin, k) + 10 * CYCLE_NS < now {
            // Far behind (suspended): skip, do not burst.
            origin = now;
            k = 1;
        }
        let asked = monotonic_now_ns();
        let mut guard = s.lock();
        let lock_ms = (monotonic_now_ns() - asked) as f64 / 1e6;
        if late_ms > LATE_TICK_MS || lock_ms > LATE_TICK_MS {
            eprintln!("ur-sim: tick {late_ms:.1} ms late, lock waited {lock_ms:.1} ms");
        }
        let core = &mut *guard;
        let ran_late_ns = monotonic_now_ns().saturating_sub(next);
        core.sim.cycle();
        record_cycle(&mut trace, &core.sim, || {
            core.conns
                .iter()
                .map(|(_, c)| c.timing.commands_since_cycle())
                .sum()
        });
        let cycle = core.sim.cycles();
        let mut dead = Vec::new();
        let msgs: Vec<_> = std::iter::from_fn(|| core.sim.pop_log()).collect();
        for m in msgs.iter().filter(|m| m.level <= MESSAGE_ERROR) {
            // Errors (protective stops, script failures) also go to the simulator's own log.
            eprintln!("ur-sim: {}", m.text);
        }
        for (id, c) in core.conns.iter_mut() {
            // This cycle took the inputs written since the last one.
            c.timing.on_cycle(ran_late_ns);
            if !c.session.output_due(cycle) {
                continue;
            }
            let mut write = |bytes: &[u8]| c.stream.write_all(bytes).is_ok();
            let mut ok = true;
            for m in &msgs {
                let level = if m.level <= MESSAGE_ERROR {
                    MESSAGE_ERROR
                } else {
                    MESSAGE_INFO
                };
                if let Ok(n) = encode::text(&mut buf, &m.text, "ur-sim", level) {
                    ok &= write(&buf[..n]);
                }
            }
            match c.session.encode_output(&core.sim, &mut buf) {
                Ok(n) => ok &= write(&buf[..n]),
                Err(_) => ok = false,
            }
            c.timing.on_state_sent(monotonic_now_ns());
            if !ok {
                dead.push(*id);
            }
        }
        for id in dead {
            if let Some(i) = core.conns.iter().position(|(k, _)| *k == id) {
                let (_, c) = core.conns.remove(i);
                c.session.release(&mut core.owners);
                close_timing(&mut core.timing_closed, &c.timing);
                let _ = c.stream.shutdown(Shutdown::Both);
            }
        }
    }
    if let Some(w) = trace.as_mut() {
        let _ = w.flush();
    }
}

/// Adds a closed connection's command timing to the server's and, if it sent commands,
/// prints its line.
pub(super) fn close_timing(closed: &mut CommandTimingStats, timing: &CommandTiming) {
    let t = timing.stats();
    if t.cycles > 0 {
        eprintln!("ur-sim: RTDE client: {}", t.line());
    }
    closed.merge(t);
}
