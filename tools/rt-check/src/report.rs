//! The report: every finding, a summary, as text for people or JSON for scripts.

use serde::Serialize;

use crate::checks::{LoopCpu, evaluate};
use crate::facts::Facts;
use crate::finding::{Finding, Options, Status};

/// How many findings came out each way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Summary {
    /// [`Status::Ok`] findings.
    pub ok: usize,
    /// [`Status::Warn`] findings.
    pub warn: usize,
    /// [`Status::Fail`] findings.
    pub fail: usize,
    /// [`Status::Unknown`] findings.
    pub unknown: usize,
}

/// The checks' outcome on one machine.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Report {
    /// The loop CPU checked for, when known.
    pub loop_cpu: Option<u32>,
    /// The online CPUs, when known (`0-3`).
    pub online_cpus: Option<String>,
    /// rt-loop's SCHED_FIFO priority checked for.
    pub priority: u32,
    /// One finding per check.
    pub findings: Vec<Finding>,
    /// The counts.
    pub summary: Summary,
}

impl Report {
    /// Runs every check on `facts`.
    pub fn new(facts: &Facts, opts: &Options) -> Self {
        let cpus = LoopCpu::resolve(facts, opts);
        let findings = evaluate(facts, opts);
        let mut summary = Summary::default();
        for f in &findings {
            match f.status {
                Status::Ok => summary.ok += 1,
                Status::Warn => summary.warn += 1,
                Status::Fail => summary.fail += 1,
                Status::Unknown => summary.unknown += 1,
            }
        }
        Self {
            loop_cpu: cpus.cpu.ok(),
            online_cpus: cpus.online.ok().map(|s| s.to_string()),
            priority: opts.priority,
            findings,
            summary,
        }
    }

    /// The finding of check `name`, if there is one.
    pub fn finding(&self, name: &str) -> Option<&Finding> {
        self.findings.iter().find(|f| f.check == name)
    }

    /// Whether `--strict` should fail: any finding Warn or Fail.
    pub fn has_problems(&self) -> bool {
        self.summary.warn + self.summary.fail > 0
    }

    /// The text report: a header, one line per check (status, name, what was found) with its
    /// advice on the line below, and the summary.
    pub fn text(&self) -> String {
        let mut out = String::new();
        let cpu = self
            .loop_cpu
            .map_or_else(|| "unknown".to_owned(), |c| c.to_string());
        let online = self.online_cpus.as_deref().unwrap_or("unknown");
        out.push_str(&format!(
            "rt-check: loop CPU {cpu} (online CPUs {online}), SCHED_FIFO priority {}\n",
            self.priority
        ));
        for f in &self.findings {
            let label = format!("[{}]", f.status.label());
            out.push_str(&format!("{label:<9} {:<16} {}\n", f.check, f.found));
            if let Some(a) = &f.advice {
                out.push_str(&format!("{:27}fix: {a}\n", ""));
            }
        }
        let s = &self.summary;
        out.push_str(&format!(
            "summary: {} ok, {} warn, {} fail, {} unknown; advice only, exit 0 (--strict exits 1 on any warn or fail)\n",
            s.ok, s.warn, s.fail, s.unknown
        ));
        out
    }

    /// The report as pretty-printed JSON.
    pub fn json(&self) -> String {
        // Serializing plain strings, numbers and enums into a String cannot fail; should it
        // ever, the error text stands in for the report.
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}
