//! The live status line: cycle jitter, chunk latency, correction activity, gate state, adapter
//! version and episode outcomes, in one line redrawn in place (sans-IO: fed with telemetry
//! samples and inference's status samples, rendered to a string).

use shm_types::inference_to_tools::InferenceStatus;
use shm_types::rt_to_tools::Telemetry;

/// Everything the status line shows.
#[derive(Clone, Debug, Default)]
pub struct StatusLine {
    /// What the story is doing.
    pub phase: String,
    /// Newest telemetry from rt-loop.
    pub telemetry: Option<Telemetry>,
    /// Newest inference status.
    pub inference: Option<InferenceStatus>,
    /// Outcomes so far, in order (`S` success, `F` failure, `A` aborted).
    pub outcomes: String,
    /// How far the trainer is (`train 120/500 ~40s`), while it runs.
    pub trainer: Option<String>,
    /// Seconds since the demo started.
    pub elapsed_s: f64,
}

impl StatusLine {
    /// The line (no newline; fits about 150 columns).
    pub fn render(&self) -> String {
        let mut s = format!("[{:>6.1}s] {:<22}", self.elapsed_s, self.phase);
        match &self.telemetry {
            Some(t) => {
                s.push_str(&format!(
                    " | jitter p99 {:>5.0}us max {:>5.0}us miss {}",
                    t.wake_latency_p99_ns as f64 / 1e3,
                    t.wake_latency_max_ns as f64 / 1e3,
                    t.deadline_misses
                ));
                s.push_str(&format!(
                    " | nudge {} |b| {:>4.1}cm {:>4.1}deg",
                    if t.nudge_active != 0 { "ON " } else { "off" },
                    t.offset_translation_m as f64 * 100.0,
                    (t.offset_rotation_rad as f64).to_degrees()
                ));
                s.push_str(&format!(
                    " | gate {}",
                    if t.gate_open != 0 { "OPEN  " } else { "closed" }
                ));
            }
            None => s.push_str(" | rt-loop: no telemetry"),
        }
        match &self.inference {
            Some(i) => {
                s.push_str(&format!(
                    " | chunk p50 {:.1}ms p99 {:.1}ms",
                    i.p50_us as f64 / 1e3,
                    i.p99_us as f64 / 1e3
                ));
                match i.adapter() {
                    Some(v) => s.push_str(&format!(" | adapter v{v}")),
                    None => s.push_str(" | adapter none"),
                }
            }
            None => s.push_str(" | inference: -"),
        }
        if let Some(t) = &self.trainer {
            s.push_str(&format!(" | {t}"));
        }
        s.push_str(&format!(
            " | episodes {}",
            if self.outcomes.is_empty() {
                "-"
            } else {
                &self.outcomes
            }
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_every_part() {
        let t = Telemetry {
            wake_latency_p99_ns: 42_000,
            wake_latency_max_ns: 80_000,
            deadline_misses: 0,
            nudge_active: 1,
            offset_translation_m: 0.012,
            gate_open: 1,
            ..Telemetry::default()
        };
        let line = StatusLine {
            phase: "corrected rollouts".into(),
            telemetry: Some(t),
            inference: Some(InferenceStatus {
                chunks: 3,
                p50_us: 7000,
                p99_us: 9000,
                max_us: 9000,
                adapter_id: 1,
                adapter_version: 1,
                gate_open_rate: 1.0,
                ..InferenceStatus::default()
            }),
            outcomes: "FFS".into(),
            trainer: Some("train 120/500 ~40s".into()),
            elapsed_s: 12.5,
        }
        .render();
        for part in [
            "p99    42us",
            "nudge ON",
            "1.2cm",
            "gate OPEN",
            "chunk p50 7.0ms",
            "adapter v1",
            "episodes FFS",
            "train 120/500 ~40s",
        ] {
            assert!(line.contains(part), "{part:?} missing in {line:?}");
        }
    }
}
