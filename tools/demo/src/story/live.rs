//! The story's live output: the status line, redrawn in place or printed once a second, and
//! the story's messages, which also go into the report's log.

use super::super::status::StatusLine;
use super::super::telemetry_tap::TelemetryTap;
use crate::report::{ReportInput, TelemetrySample};
use shm_types::rt_to_tools::Telemetry;
use std::io::Write;
use std::time::{Duration, Instant};

pub(super) struct Live {
    pub(super) started: Instant,
    pub(super) status: StatusLine,
    pub(super) telemetry: Vec<TelemetrySample>,
    /// The newest telemetry sample and when it arrived.
    pub(super) latest: Option<(Telemetry, Instant)>,
    pub(super) last_draw: Instant,
    pub(super) live_line: bool,
}

impl Live {
    /// Output starting now: the status line redrawn in place when `live_line`, else printed
    /// once a second.
    pub(super) fn new(live_line: bool) -> Self {
        Self {
            started: Instant::now(),
            status: StatusLine::default(),
            telemetry: Vec::new(),
            latest: None,
            last_draw: Instant::now(),
            live_line,
        }
    }

    pub(super) fn tick(&mut self, tap: &mut TelemetryTap) {
        for s in tap.drain() {
            self.telemetry.push(TelemetrySample::from_payload(&s));
            self.status.telemetry = Some(s);
            self.latest = Some((s, Instant::now()));
        }
        if tap.inference_status.is_some() {
            self.status.inference = tap.inference_status;
        }
        if self.last_draw.elapsed() < Duration::from_millis(if self.live_line { 200 } else { 1000 })
        {
            return;
        }
        self.last_draw = Instant::now();
        self.status.elapsed_s = self.started.elapsed().as_secs_f64();
        let line = self.status.render();
        let mut out = std::io::stdout().lock();
        if self.live_line {
            let _ = write!(out, "\r\x1b[2K{line}");
        } else {
            let _ = writeln!(out, "{line}");
        }
        let _ = out.flush();
    }

    pub(super) fn say(&mut self, report: &mut ReportInput, msg: String) {
        let mut out = std::io::stdout().lock();
        if self.live_line {
            let _ = write!(out, "\r\x1b[2K");
        }
        let _ = writeln!(out, "demo: {msg}");
        report.log.push(msg);
    }
}
