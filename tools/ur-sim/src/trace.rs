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
//! | 65 | 7 | zero |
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
}
