//! What the simulated arm did, one record per controller cycle (`ur-sim --trace FILE`): the
//! measured TCP pose, the modes and whether a program ran. Fault tests read it to measure
//! what a person beside the robot would see: the largest TCP step in one cycle and how long
//! the arm took to come to rest after a fault.
//!
//! The file is `MAGIC` then fixed-size little-endian records ([`RECORD_LEN`] bytes):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | `wall_ns`: CLOCK_MONOTONIC when the cycle ran, ns (u64) |
//! | 8 | 48 | `tcp`: x y z rx ry rz, m and rotation vector (6 × f64) |
//! | 56 | 4 | `robot_mode` (i32) |
//! | 60 | 4 | `safety_mode` (i32) |
//! | 64 | 1 | flags: bit 0 a program runs, bit 1 the arm moves |
//! | 65 | 1 | commands the cycle took, plus one (0: not recorded, as in older traces; saturates at 255) |
//! | 66 | 6 | zero |
//!
//! The writer flushes once a second of cycles, so a reader sees all but the last second while
//! the simulator runs and a trailing partial record (a killed simulator) is ignored.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;

/// First bytes of a trace file.
pub const MAGIC: &[u8; 8] = b"URSIMTR1";
/// Bytes of one record.
pub const RECORD_LEN: usize = 72;
/// Records between flushes (one second of 125 Hz cycles).
const FLUSH_EVERY: u32 = 125;

/// One controller cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceRecord {
    /// CLOCK_MONOTONIC when the cycle ran, ns.
    pub wall_ns: u64,
    /// Measured TCP pose (x y z m, rotation vector rad).
    pub tcp: [f64; 6],
    /// RTDE `robot_mode`.
    pub robot_mode: i32,
    /// RTDE `safety_mode`.
    pub safety_mode: i32,
    /// A program (the servo script) was running.
    pub program_running: bool,
    /// The arm was moving (any joint speed above the simulator's rest threshold).
    pub moving: bool,
    /// How many RTDE commands arrived since the cycle before (0: the cycle held the last
    /// target; 2 or more: it used the newest and skipped the others), saturating at 254;
    /// `None` in a trace written before the count was recorded.
    pub commands: Option<u8>,
}

impl TraceRecord {
    /// The record's bytes.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..8].copy_from_slice(&self.wall_ns.to_le_bytes());
        for (i, v) in self.tcp.iter().enumerate() {
            b[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        b[56..60].copy_from_slice(&self.robot_mode.to_le_bytes());
        b[60..64].copy_from_slice(&self.safety_mode.to_le_bytes());
        b[64] = u8::from(self.program_running) | (u8::from(self.moving) << 1);
        b[65] = self.commands.map_or(0, |n| n.min(254) + 1);
        b
    }

    /// The record of `b`.
    pub fn decode(b: &[u8; RECORD_LEN]) -> Self {
        let f = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        Self {
            wall_ns: u64::from_le_bytes(b[0..8].try_into().expect("8 bytes")),
            tcp: std::array::from_fn(|i| f(8 + 8 * i)),
            robot_mode: i32::from_le_bytes(b[56..60].try_into().expect("4 bytes")),
            safety_mode: i32::from_le_bytes(b[60..64].try_into().expect("4 bytes")),
            program_running: b[64] & 1 != 0,
            moving: b[64] & 2 != 0,
            commands: b[65].checked_sub(1),
        }
    }

    /// Distance the TCP moved from `prev` to this record, m.
    pub fn step_from(&self, prev: &Self) -> f64 {
        let d: f64 = (0..3).map(|i| (self.tcp[i] - prev.tcp[i]).powi(2)).sum();
        d.sqrt()
    }
}

/// Appends records to a trace file.
pub struct TraceWriter {
    out: BufWriter<File>,
    since_flush: u32,
}

impl TraceWriter {
    /// Creates `path` (an existing file is an error: a trace is never overwritten).
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = File::options().write(true).create_new(true).open(path)?;
        let mut out = BufWriter::with_capacity(RECORD_LEN * FLUSH_EVERY as usize + 64, file);
        out.write_all(MAGIC)?;
        out.flush()?;
        Ok(Self {
            out,
            since_flush: 0,
        })
    }

    /// Appends `r`, flushing once a second of cycles.
    pub fn push(&mut self, r: &TraceRecord) -> std::io::Result<()> {
        self.out.write_all(&r.encode())?;
        self.since_flush += 1;
        if self.since_flush >= FLUSH_EVERY {
            self.since_flush = 0;
            self.out.flush()?;
        }
        Ok(())
    }

    /// Writes what is buffered.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.since_flush = 0;
        self.out.flush()
    }
}

/// Why a trace file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be opened or read.
    #[error("trace {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file does not begin with [`MAGIC`].
    #[error("trace {path}: not a ur-sim trace (no {MAGIC:?} header)")]
    NotATrace {
        /// The file.
        path: String,
    },
}

/// Every whole record of the trace at `path` (a trailing partial record is left out).
pub fn read(path: &Path) -> Result<Vec<TraceRecord>, TraceError> {
    let name = || path.display().to_string();
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| TraceError::Io {
            path: name(),
            source,
        })?;
    let body = bytes
        .strip_prefix(MAGIC.as_slice())
        .ok_or_else(|| TraceError::NotATrace { path: name() })?;
    Ok(body
        .chunks_exact(RECORD_LEN)
        .map(|c| TraceRecord::decode(c.try_into().expect("exact chunk")))
        .collect())
}

/// The largest TCP step between two consecutive cycles of `records`, m (0 with fewer than
/// two records).
pub fn largest_step(records: &[TraceRecord]) -> f64 {
    records
        .windows(2)
        .map(|w| w[1].step_from(&w[0]))
        .fold(0.0, f64::max)
}

/// Cycles after an irregular command cycle whose steps may still carry servoj's catch-up: its
/// tracking (a 33 ms time constant at the defaults, 4 cycles) has made up most of a one-period
/// jump of its target by then.
const CATCH_UP_CYCLES: usize = 3;

/// Whether cycle `i` took its command irregularly: two or more at once (it skipped one), or
/// none while the client was sending (a command came within [`CATCH_UP_CYCLES`] after it).
/// The end of a session (no command after) and records without a count are regular.
fn irregular(records: &[TraceRecord], i: usize) -> bool {
    match records[i].commands {
        Some(0) => records[i + 1..records.len().min(i + 1 + CATCH_UP_CYCLES)]
            .iter()
            .any(|r| r.commands.is_some_and(|n| n > 0)),
        Some(n) => n >= 2,
        None => false,
    }
}

/// The largest TCP step of `records` per command period it may span, m. A step counts
/// against one cycle's travel, or two when it or one of the [`CATCH_UP_CYCLES`] cycles before
/// it took its command irregularly ([`TraceRecord::commands`]): where a controller cycle held
/// the target or skipped a command — on a shared host, the client's or the controller's
/// thread was held up — the target moves by two commands' travel in one cycle, and a
/// servoj that follows it is no jump. A trace without command counts gives
/// [`largest_step`].
pub fn largest_step_per_command(records: &[TraceRecord]) -> f64 {
    let flagged: Vec<bool> = (0..records.len()).map(|i| irregular(records, i)).collect();
    (1..records.len())
        .map(|i| {
            let from = i.saturating_sub(CATCH_UP_CYCLES);
            let periods = if flagged[from..=i].iter().any(|f| *f) {
                2.0
            } else {
                1.0
            };
            records[i].step_from(&records[i - 1]) / periods
        })
        .fold(0.0, f64::max)
}

/// The largest change of the TCP's per-cycle step from one cycle to the next, m: the
/// velocity change in one cycle times the cycle (acceleration × dt²). Motion at any speed
/// within limits changes its step by little; a jump — the arm teleported, or stopped or
/// started in one cycle — changes it by the whole step.
pub fn largest_step_change(records: &[TraceRecord]) -> f64 {
    records
        .windows(3)
        .map(|w| {
            let d: f64 = (0..3)
                .map(|i| ((w[2].tcp[i] - w[1].tcp[i]) - (w[1].tcp[i] - w[0].tcp[i])).powi(2))
                .sum();
            d.sqrt()
        })
        .fold(0.0, f64::max)
}

/// The first cycle at or after `from_ns` from which the arm stays at rest to the end of
/// `records` (the TCP moves less than `still_m` per cycle): its `wall_ns`, or `None` when the
/// arm still moves at the end.
pub fn at_rest_from(records: &[TraceRecord], from_ns: u64, still_m: f64) -> Option<u64> {
    let start = records.iter().position(|r| r.wall_ns >= from_ns)?;
    let tail = &records[start..];
    let last_moving = tail
        .windows(2)
        .rposition(|w| w[1].step_from(&w[0]) >= still_m);
    match last_moving {
        None => Some(tail[0].wall_ns),
        Some(i) if i + 2 < tail.len() => Some(tail[i + 1].wall_ns),
        Some(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t: u64, x: f64) -> TraceRecord {
        TraceRecord {
            wall_ns: t,
            tcp: [x, -0.7, 0.3, 0.0, 3.0, 0.0],
            robot_mode: 7,
            safety_mode: 1,
            program_running: true,
            moving: false,
            commands: Some(1),
        }
    }

    #[test]
    fn records_round_trip_and_a_partial_one_is_left_out() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.trace");
        let mut w = TraceWriter::create(&path).unwrap();
        let rs: Vec<_> = (0..3).map(|i| rec(i * 8, 0.001 * i as f64)).collect();
        for r in &rs {
            w.push(r).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        assert!(TraceWriter::create(&path).is_err(), "never overwritten");
        let mut f = File::options().append(true).open(&path).unwrap();
        f.write_all(&[1, 2, 3]).unwrap();
        assert_eq!(read(&path).unwrap(), rs);
        std::fs::write(&path, b"nonsense").unwrap();
        assert!(matches!(read(&path), Err(TraceError::NotATrace { .. })));
    }

    #[test]
    fn steps_and_rest_are_measured_per_cycle() {
        let rs: Vec<_> = [0.0, 0.002, 0.003, 0.003, 0.003]
            .iter()
            .enumerate()
            .map(|(i, x)| rec(i as u64 * 8, *x))
            .collect();
        assert!((largest_step(&rs) - 0.002).abs() < 1e-12);
        // Steps of 2, 1, 0 and 0 mm: changes of 1, 1 and 0 mm.
        assert!((largest_step_change(&rs) - 0.001).abs() < 1e-12);
        // At rest, then 2 mm in one cycle: a jump changes the step by the whole step.
        let jump: Vec<_> = [0.0, 0.0, 0.002]
            .iter()
            .enumerate()
            .map(|(i, x)| rec(i as u64 * 8, *x))
            .collect();
        assert!((largest_step_change(&jump) - 0.002).abs() < 1e-12);
        let steady: Vec<_> = (0..5).map(|i| rec(i * 8, 0.0018 * i as f64)).collect();
        assert!(
            largest_step_change(&steady) < 1e-12,
            "constant speed is no jump"
        );
        assert_eq!(at_rest_from(&rs, 0, 1e-5), Some(16));
        assert_eq!(at_rest_from(&rs, 30, 1e-5), Some(32));
        assert_eq!(at_rest_from(&rs[..3], 0, 1e-5), None);
    }

    #[test]
    fn a_trace_without_command_counts_reads_as_unknown() {
        let mut b = rec(8, 0.1).encode();
        b[65] = 0; // what every trace written before the count had there
        assert_eq!(TraceRecord::decode(&b).commands, None);
        for n in [0u8, 1, 2, 254] {
            let r = TraceRecord {
                commands: Some(n),
                ..rec(8, 0.1)
            };
            assert_eq!(TraceRecord::decode(&r.encode()), r);
        }
    }

    /// A trace at 1.8 mm per cycle whose cycle 3 took the commands given.
    fn with_cycle_3(commands: Option<u8>, catch_up_mm: f64) -> Vec<TraceRecord> {
        let mut x = 0.0;
        (0..10)
            .map(|i| {
                x += match i {
                    0 => 0.0,
                    3 => 0.0012, // the held target: the arm slows
                    4 => catch_up_mm * 1e-3,
                    _ => 0.0018,
                };
                TraceRecord {
                    commands: if i == 3 { commands } else { Some(1) },
                    ..rec(i * 8, x)
                }
            })
            .collect()
    }

    #[test]
    fn a_step_after_a_held_or_skipped_command_counts_against_two_periods() {
        // Cycle 3 held the target, cycle 4 caught up by 2.6 mm: 1.3 mm per period.
        let held = with_cycle_3(Some(0), 2.6);
        assert!((largest_step(&held) - 0.0026).abs() < 1e-12);
        assert!((largest_step_per_command(&held) - 0.0018).abs() < 1e-12);
        let skipped = with_cycle_3(Some(2), 2.6);
        assert!((largest_step_per_command(&skipped) - 0.0018).abs() < 1e-12);
        // The same step where every cycle took its one command is judged as it is.
        let regular = with_cycle_3(Some(1), 2.6);
        assert!((largest_step_per_command(&regular) - 0.0026).abs() < 1e-12);
        // Older traces: nothing is excused.
        let unknown: Vec<_> = held
            .iter()
            .map(|r| TraceRecord {
                commands: None,
                ..*r
            })
            .collect();
        assert!((largest_step_per_command(&unknown) - 0.0026).abs() < 1e-12);
        // A jump of 10 mm after a held command is still 5 mm per period.
        let jump = with_cycle_3(Some(0), 10.0);
        assert!((largest_step_per_command(&jump) - 0.005).abs() < 1e-12);
        // The client stopped sending (no command after cycle 3): not excused.
        let mut ended = with_cycle_3(Some(0), 2.6);
        for r in &mut ended[3..] {
            r.commands = Some(0);
        }
        assert!((largest_step_per_command(&ended) - 0.0026).abs() < 1e-12);
    }
}
