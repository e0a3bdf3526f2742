//! The live status line: cycle jitter, chunk latency, correction activity, gate state, adapter
//! version and episode outcomes, in one line redrawn in place (sans-IO: fed with telemetry
//! samples and inference's status lines, rendered to a string).

use shm_types::rt_to_tools::Telemetry;

/// Inference's latest `inference: status …` line, parsed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InferenceStatus {
    /// Chunks served.
    pub chunks: u64,
    /// Chunks that failed.
    pub failed: u64,
    /// Chunk latency p50, µs.
    pub p50_us: u64,
    /// Chunk latency p99, µs.
    pub p99_us: u64,
    /// Chunk latency max, µs.
    pub max_us: u64,
    /// Adapter (`none` or `<id> v<version>`).
    pub adapter: String,
    /// Fraction of chunks that ran the adapted head.
    pub gate_open_rate: f64,
}

fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let at = line.find(&format!(" {key}="))? + key.len() + 2;
    let rest = &line[at..];
    Some(rest.split(' ').next().unwrap_or(""))
}

fn number(line: &str, key: &str) -> Option<u64> {
    field(line, key)?.trim_end_matches("us").parse().ok()
}

impl InferenceStatus {
    /// Parses the newest status line in `log` (inference's output), if any.
    pub fn parse_latest(log: &str) -> Option<Self> {
        let line = log
            .lines()
            .rev()
            .find(|l| l.starts_with("inference: status "))?;
        Self::parse(line)
    }

    /// Parses one `inference: status …` line.
    pub fn parse(line: &str) -> Option<Self> {
        let adapter = {
            let at = line.find(" adapter=")? + " adapter=".len();
            let rest = &line[at..];
            let end = rest.find(" gate_open_rate=").unwrap_or(rest.len());
            rest[..end].to_owned()
        };
        Some(Self {
            chunks: number(line, "chunks")?,
            failed: number(line, "failed").unwrap_or(0),
            p50_us: number(line, "p50").unwrap_or(0),
            p99_us: number(line, "p99").unwrap_or(0),
            max_us: number(line, "max").unwrap_or(0),
            adapter,
            gate_open_rate: field(line, "gate_open_rate")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0.0),
        })
    }

    /// The adapter's version, when one is loaded.
    pub fn adapter_version(&self) -> Option<u32> {
        self.adapter
            .split(" v")
            .nth(1)
            .and_then(|v| v.trim().parse().ok())
    }
}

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
                match i.adapter_version() {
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
    fn parses_inference_status_with_and_without_adapter() {
        let log = "inference: ready\ninference: status chunks=12 failed=0 p50=8123us p99=9400us max=9900us adapter=none gate_open_rate=0.000 records_dropped=0\n\
                   inference: status chunks=40 failed=1 p50=8000us p99=9000us max=12000us adapter=00ab00cd00ef0011 v2 gate_open_rate=0.250 records_dropped=0\n";
        let s = InferenceStatus::parse_latest(log).unwrap();
        assert_eq!(s.chunks, 40);
        assert_eq!(s.failed, 1);
        assert_eq!(s.p99_us, 9000);
        assert_eq!(s.adapter, "00ab00cd00ef0011 v2");
        assert_eq!(s.adapter_version(), Some(2));
        assert!((s.gate_open_rate - 0.25).abs() < 1e-9);
        let first = InferenceStatus::parse(log.lines().nth(1).unwrap()).unwrap();
        assert_eq!(first.adapter_version(), None);
        assert!(InferenceStatus::parse_latest("inference: ready\n").is_none());
    }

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
            inference: InferenceStatus::parse("inference: status chunks=3 failed=0 p50=7000us p99=9000us max=9000us adapter=0000000000000001 v1 gate_open_rate=1.000 records_dropped=0"),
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
