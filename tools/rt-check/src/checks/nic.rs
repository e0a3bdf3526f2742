//! The NIC's interrupts should stay off the loop CPU, and irqbalance must not move them back.

use super::{LoopCpu, first_line};
use crate::cpulist::CpuSet;
use crate::facts::{Facts, paths};
use crate::finding::{Finding, Options};
use crate::irqs;

const CHECK: &str = "nic-irq";

/// The IRQs of the interfaces checked (`--nic`, else every one with a device), or the
/// Unknown finding that says why there are none.
fn chosen_irqs(f: &Facts, opts: &Options) -> Result<Vec<irqs::NicIrq>, Finding> {
    let (table, ifaces) = match (&f.interrupts, &f.net) {
        (Ok(t), Ok(i)) => (t, i),
        (Err(e), _) | (_, Err(e)) => return Err(Finding::unknown(CHECK, e.describe())),
    };
    let chosen: Vec<_> = ifaces
        .iter()
        .filter(|i| opts.nic.as_ref().is_none_or(|n| *n == i.name))
        .cloned()
        .collect();
    if let Some(n) = &opts.nic
        && chosen.is_empty()
    {
        let names: Vec<&str> = ifaces.iter().map(|i| i.name.as_str()).collect();
        return Err(Finding::unknown(
            CHECK,
            format!(
                "no interface {n} in {} (there: {})",
                paths::NET,
                names.join(", ")
            ),
        ));
    }
    let found = irqs::nic_irqs(table, &chosen);
    if found.is_empty() {
        let devices: Vec<&str> = chosen
            .iter()
            .filter(|i| i.device.is_some())
            .map(|i| i.name.as_str())
            .collect();
        return Err(Finding::unknown(
            CHECK,
            if devices.is_empty() {
                format!(
                    "no interface with a device in {} (only virtual ones)",
                    paths::NET
                )
            } else {
                format!("no IRQ of {} in {}", devices.join(", "), paths::INTERRUPTS)
            },
        ));
    }
    Ok(found)
}

/// No IRQ of the network interfaces (or of `--nic`) may be allowed on the loop CPU: its
/// handler (and, on PREEMPT_RT, the softirq work behind it) would run there, between the
/// loop's cycles or in them.
pub fn nic_irqs(f: &Facts, opts: &Options, cpus: &LoopCpu) -> Finding {
    let cpu = match &cpus.cpu {
        Ok(c) => *c,
        Err(e) => return Finding::unknown(CHECK, e.clone()),
    };
    let found = match chosen_irqs(f, opts) {
        Ok(found) => found,
        Err(finding) => return finding,
    };
    let others = cpus
        .others()
        .filter(|o| !o.is_empty())
        .map_or_else(|| format!("<the CPUs but {cpu}>"), |o| o.to_string());
    let mut on_loop = Vec::new();
    let mut off_loop = Vec::new();
    let mut unread = Vec::new();
    for irq in &found {
        let text = f
            .irq_affinity
            .iter()
            .find(|(n, _)| *n == irq.irq)
            .map(|(_, t)| t.clone())
            .unwrap_or_else(|| {
                Err(crate::facts::ReadError::missing(&paths::irq_affinity(
                    irq.irq,
                )))
            });
        let label = format!("IRQ {} ({} {})", irq.irq, irq.iface, irq.name);
        match text.as_deref().map(|t| CpuSet::parse(first_line(t))) {
            Ok(Ok(set)) if set.contains(cpu) => {
                on_loop.push((irq.irq, format!("{label} on {set}")))
            }
            Ok(Ok(set)) => off_loop.push(format!("{label} on {set}")),
            Ok(Err(e)) => unread.push(format!("{}: {e}", paths::irq_affinity(irq.irq))),
            Err(e) => unread.push(e.describe()),
        }
    }
    if !on_loop.is_empty() {
        let cmds: Vec<String> = on_loop
            .iter()
            .map(|(n, _)| format!("echo {others} > {}", paths::irq_affinity(*n)))
            .collect();
        let what: Vec<&str> = on_loop.iter().map(|(_, s)| s.as_str()).collect();
        return Finding::warn(
            CHECK,
            format!("{} may run on loop CPU {cpu}", what.join(", ")),
            format!(
                "{} (as root, after every boot: a oneshot unit or udev rule), or boot with irqaffinity={others} and isolcpus=managed_irq,domain,{cpu}; keep irqbalance off the loop CPU (see irqbalance)",
                cmds.join("; ")
            ),
        );
    }
    if !unread.is_empty() {
        return Finding::unknown(CHECK, unread.join("; "));
    }
    Finding::ok(
        CHECK,
        format!("{}: none on loop CPU {cpu}", off_loop.join(", ")),
    )
}

/// irqbalance rewrites IRQ affinities every few seconds: it must be told to leave the loop
/// CPU alone (or be stopped), or it undoes the NIC advice.
pub fn irqbalance(f: &Facts, cpus: &LoopCpu) -> Finding {
    const CHECK: &str = "irqbalance";

    let names = match &f.processes {
        Ok(n) => n,
        Err(e) => return Finding::unknown(CHECK, e.describe()),
    };
    if !names.iter().any(|n| n == "irqbalance") {
        return Finding::ok(CHECK, "irqbalance is not running");
    }
    let cpu = cpus
        .cpu
        .as_ref()
        .map_or_else(|_| "<loop CPU>".to_owned(), u32::to_string);
    Finding::warn(
        CHECK,
        "irqbalance is running: it moves IRQs onto any CPU it sees fit, the loop CPU included",
        format!(
            "IRQBALANCE_BANNED_CPULIST={cpu} in /etc/default/irqbalance (or /etc/sysconfig/irqbalance), then systemctl restart irqbalance; or systemctl disable --now irqbalance"
        ),
    )
}
