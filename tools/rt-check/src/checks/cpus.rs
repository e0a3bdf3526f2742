//! The loop's CPU: isolated from the scheduler and the tick, at full frequency, without a
//! busy sibling hyperthread.

use super::{LoopCpu, first_line, flag, param, value};
use crate::cpulist::CpuSet;
use crate::facts::{Facts, Text, paths};
use crate::finding::Finding;

/// Where boot parameters go.
const GRUB: &str = "(GRUB_CMDLINE_LINUX in /etc/default/grub, then update-grub and reboot)";

/// The CPUs the kernel isolates, from `file` when readable (the kernel's own word) or else
/// from the `name=` boot parameter; `isolcpus=`'s flags (`nohz,domain,managed_irq`) are
/// skipped. `absent_is_none`: a missing `file` means no CPU (`nohz_full` is absent on kernels
/// built without NO_HZ_FULL).
fn cpus_from(
    file: &Text,
    cmdline: Option<&str>,
    name: &str,
    absent_is_none: bool,
) -> Result<CpuSet, String> {
    match file {
        Ok(t) => CpuSet::parse(t).map_err(|e| e.to_string()),
        Err(e) => match cmdline.and_then(|c| param(c, name)) {
            Some(v) => {
                let list: Vec<&str> = v
                    .split(',')
                    .filter(|p| p.starts_with(|c: char| c.is_ascii_digit()))
                    .collect();
                CpuSet::parse(&list.join(",")).map_err(|e| e.to_string())
            }
            None if cmdline.is_some() || (e.not_found && absent_is_none) => Ok(CpuSet::default()),
            None => Err(e.describe()),
        },
    }
}

/// The loop CPU should be in `isolcpus` (no other task is scheduled there) and `nohz_full`
/// (no tick while the loop runs; it implies `rcu_nocbs` on current kernels), and not be CPU 0
/// (housekeeping, and never tickless).
pub fn isolation(f: &Facts, cpus: &LoopCpu) -> Finding {
    const CHECK: &str = "isolation";
    let (online, cpu) = match (&cpus.online, &cpus.cpu) {
        (Ok(o), Ok(c)) => (o, *c),
        (Err(e), _) | (_, Err(e)) => return Finding::unknown(CHECK, e.clone()),
    };
    if !online.contains(cpu) {
        return Finding::fail(
            CHECK,
            format!("loop CPU {cpu} is not online (online: {online})"),
            format!(
                "pick an online CPU: rt-check --cpu N and [rt] cpu = N in rt-loop.toml, N in {online}"
            ),
        );
    }
    let cmdline = f.cmdline.as_ref().ok().map(String::as_str);
    let isolated = cpus_from(&f.isolated, cmdline, "isolcpus", false);
    let nohz = cpus_from(&f.nohz_full, cmdline, "nohz_full", true);
    let (isolated, nohz) = match (isolated, nohz) {
        (Ok(i), Ok(n)) => (i, n),
        (Err(e), _) | (_, Err(e)) => {
            let cmd = f
                .cmdline
                .as_ref()
                .err()
                .map(|e| format!("; {}", e.describe()));
            return Finding::unknown(CHECK, format!("{e}{}", cmd.unwrap_or_default()));
        }
    };
    let rcu = cmdline.and_then(|c| param(c, "rcu_nocbs")).unwrap_or("");
    let state = format!(
        "isolated: {}; nohz_full: {}; rcu_nocbs: {}",
        or_none(&isolated),
        or_none(&nohz),
        if rcu.is_empty() { "none" } else { rcu }
    );
    let rt_cpu = format!("and set [rt] cpu = {cpu} in rt-loop.toml (or rt-loop --cpu {cpu})");
    if online.len() < 2 {
        return Finding::warn(
            CHECK,
            format!("loop CPU {cpu}, the only one ({state})"),
            "one CPU only: nothing can be isolated for the loop; run the stack on a machine with at least 2 CPUs (4 with inference and the trainer)",
        );
    }
    if cpu == 0 {
        let last = online.last().unwrap_or(0);
        return Finding::warn(
            CHECK,
            format!("loop CPU 0 ({state})"),
            format!(
                "CPU 0 keeps housekeeping work (timers, RCU, most IRQs) and cannot be tickless: put the loop on another CPU, e.g. rt-check --cpu {last} {rt_cpu}"
            ),
        );
    }
    let others = online.without(cpu);
    let full = format!(
        "isolcpus=managed_irq,domain,{cpu} nohz_full={cpu} rcu_nocbs={cpu} irqaffinity={others}"
    );
    match (isolated.contains(cpu), nohz.contains(cpu)) {
        (true, true) => Finding::ok(
            CHECK,
            format!(
                "loop CPU {cpu} isolated and tickless ({state}); rt-loop must run there: [rt] cpu = {cpu} (or --cpu {cpu})"
            ),
        ),
        (true, false) => Finding::warn(
            CHECK,
            format!("loop CPU {cpu} isolated, but the scheduler tick still runs there ({state})"),
            format!("also boot with nohz_full={cpu} rcu_nocbs={cpu} {GRUB}"),
        ),
        (false, _) => Finding::warn(
            CHECK,
            format!("loop CPU {cpu} not isolated, other tasks share it ({state})"),
            format!("boot with {full} {GRUB}, {rt_cpu}"),
        ),
    }
}

fn or_none(s: &CpuSet) -> String {
    if s.is_empty() {
        "none".to_owned()
    } else {
        s.to_string()
    }
}

/// Every online CPU should run the `performance` governor (a ramping governor adds wake-up
/// latency and jitter); no `cpufreq` at all is Unknown, with the likely reason.
pub fn governor(f: &Facts, cpus: &LoopCpu) -> Finding {
    const CHECK: &str = "governor";
    if let Err(e) = &cpus.online {
        return Finding::unknown(CHECK, e.clone());
    }
    if f.governors.is_empty()
        || f.governors
            .iter()
            .all(|(_, g)| g.as_ref().is_err_and(|e| e.not_found))
    {
        return Finding::unknown_with(
            CHECK,
            "no cpufreq (/sys/devices/system/cpu/cpu*/cpufreq absent): no frequency-scaling driver, common in VMs (the host sets the frequency) or with scaling left to the firmware",
            "make sure the firmware (BIOS power profile) or the VM's host runs the CPUs at full performance, with deep C-states off",
        );
    }
    let mut slow = Vec::new();
    let mut unread = Vec::new();
    for (cpu, g) in &f.governors {
        match g {
            Ok(t) if first_line(t) == "performance" => {}
            Ok(t) => slow.push(format!("cpu{cpu} {}", first_line(t))),
            Err(e) => unread.push(e.describe()),
        }
    }
    if !slow.is_empty() {
        return Finding::warn(
            CHECK,
            format!("not performance: {}", slow.join(", ")),
            "cpupower frequency-set -g performance (or: echo performance | tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor; persist with a systemd unit or tuned)",
        );
    }
    if !unread.is_empty() {
        return Finding::unknown(CHECK, unread.join("; "));
    }
    Finding::ok(
        CHECK,
        format!("performance on all {} CPUs", f.governors.len()),
    )
}

/// SMT should be off: a sibling hyperthread shares the loop CPU's core (caches, execution
/// units) and slows it whenever it runs.
pub fn smt(f: &Facts, cpus: &LoopCpu) -> Finding {
    const CHECK: &str = "smt";
    let control = value(&f.smt_control).unwrap_or("unknown").to_owned();
    let siblings = cpus.cpu.as_ref().ok().and_then(|cpu| {
        let (_, t) = f.thread_siblings.iter().find(|(c, _)| c == cpu)?;
        let set = CpuSet::parse(t.as_ref().ok()?).ok()?;
        Some((*cpu, set.without(*cpu)))
    });
    let sibling_note = match &siblings {
        Some((cpu, s)) if !s.is_empty() => format!("; CPU {cpu} shares its core with CPU {s}"),
        _ => String::new(),
    };
    let nosmt = f.cmdline.as_ref().is_ok_and(|c| flag(c, "nosmt"));
    let advice = |cpu_note: &str| {
        format!(
            "echo off > /sys/devices/system/cpu/smt/control (until reboot) or boot with nosmt {GRUB}{cpu_note}"
        )
    };
    match value(&f.smt_active) {
        Some("1") => {
            let keep_idle = match &siblings {
                Some((cpu, s)) if !s.is_empty() => {
                    format!("; or keep the sibling idle: isolate CPUs {cpu} and {s} together")
                }
                _ => String::new(),
            };
            Finding::warn(
                CHECK,
                format!(
                    "SMT on (control: {control}){sibling_note}: the sibling hyperthread slows the loop whenever it runs"
                ),
                advice(&keep_idle),
            )
        }
        Some("0") => Finding::ok(
            CHECK,
            format!(
                "SMT off (control: {control}{})",
                if nosmt { ", nosmt" } else { "" }
            ),
        ),
        Some(other) => Finding::unknown(
            CHECK,
            format!("{} = {other:?}, expected 0 or 1", paths::SMT_ACTIVE),
        ),
        None => match &siblings {
            Some((_, s)) if !s.is_empty() => Finding::warn(
                CHECK,
                format!("no {}{sibling_note}", paths::SMT_ACTIVE),
                advice(""),
            ),
            Some(_) => Finding::ok(
                CHECK,
                format!(
                    "no {}; the loop CPU has no sibling thread",
                    paths::SMT_ACTIVE
                ),
            ),
            None => Finding::unknown(
                CHECK,
                f.smt_active
                    .as_ref()
                    .err()
                    .map_or_else(String::new, |e| e.describe()),
            ),
        },
    }
}
