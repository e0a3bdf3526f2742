//! The checks: pure functions from [`Facts`] and [`Options`] to [`Finding`]s.

mod cpus;
mod kernel;
mod limits;
mod nic;
mod sysctl;

use crate::cpulist::CpuSet;
use crate::facts::{Facts, Text, paths};
use crate::finding::{Finding, Options};

/// Every check, in the order the report lists them.
pub fn evaluate(facts: &Facts, opts: &Options) -> Vec<Finding> {
    let cpus = LoopCpu::resolve(facts, opts);
    vec![
        kernel::kernel(facts),
        cpus::isolation(facts, &cpus),
        cpus::governor(facts, &cpus),
        cpus::smt(facts, &cpus),
        limits::rtprio(facts, opts),
        limits::memlock(facts, opts),
        nic::nic_irqs(facts, opts, &cpus),
        nic::irqbalance(facts, &cpus),
        sysctl::rt_throttling(facts),
        sysctl::clocksource(facts),
        sysctl::virtualization(facts),
        sysctl::timer_migration(facts),
    ]
}

/// The online CPUs and the loop's CPU among them, or why they are not known.
#[derive(Clone, Debug)]
pub struct LoopCpu {
    /// The online CPUs (`/sys/devices/system/cpu/online`).
    pub online: Result<CpuSet, String>,
    /// The loop's CPU: `--cpu`, else the last online CPU.
    pub cpu: Result<u32, String>,
}

impl LoopCpu {
    /// Resolves the loop CPU of `opts` against the online CPUs of `facts`.
    pub fn resolve(facts: &Facts, opts: &Options) -> Self {
        let online = match &facts.cpus_online {
            Ok(t) => CpuSet::parse(t).map_err(|e| format!("{}: {e}", paths::CPUS_ONLINE)),
            Err(e) => Err(e.describe()),
        };
        let cpu = match (opts.cpu, &online) {
            (Some(c), _) => Ok(c),
            (None, Ok(set)) => set
                .last()
                .ok_or_else(|| format!("{} lists no CPU", paths::CPUS_ONLINE)),
            (None, Err(e)) => Err(format!("no --cpu given and {e}")),
        };
        Self { online, cpu }
    }

    /// The online CPUs but the loop's, when both are known.
    pub fn others(&self) -> Option<CpuSet> {
        match (&self.online, &self.cpu) {
            (Ok(set), Ok(cpu)) => Some(set.without(*cpu)),
            _ => None,
        }
    }
}

/// The first line of a file's text, trimmed.
fn first_line(text: &str) -> &str {
    text.lines().next().unwrap_or("").trim()
}

/// The trimmed first line of `text`, or `None` when it could not be read.
fn value(text: &Text) -> Option<&str> {
    text.as_ref().ok().map(|t| first_line(t))
}

/// The kernel parameters of a `/proc/cmdline` (those after a lone `--` go to init and are left
/// out).
fn kernel_params(cmdline: &str) -> impl Iterator<Item = &str> {
    cmdline.split_whitespace().take_while(|t| *t != "--")
}

/// The value of the last `name=` parameter on the command line (the kernel takes the last).
fn param<'a>(cmdline: &'a str, name: &str) -> Option<&'a str> {
    kernel_params(cmdline)
        .filter_map(|t| {
            t.split_once('=')
                .filter(|(k, _)| *k == name)
                .map(|(_, v)| v)
        })
        .last()
}

/// Whether the bare flag `name` is on the command line (`nosmt`).
fn flag(cmdline: &str, name: &str) -> bool {
    kernel_params(cmdline).any(|t| t == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_stop_at_the_init_separator() {
        let c = "ro isolcpus=1 quiet isolcpus=2-3 -- isolcpus=9 nosmt";
        assert_eq!(param(c, "isolcpus"), Some("2-3"));
        assert!(flag(c, "quiet"));
        assert!(!flag(c, "nosmt"));
    }
}
