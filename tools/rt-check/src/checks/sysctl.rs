//! Machine-wide settings: RT throttling, the clock source, virtualisation, timer migration.

use super::value;
use crate::facts::{Facts, Text, paths};
use crate::finding::Finding;

fn number(t: &Text) -> Result<i64, String> {
    match t {
        Ok(s) => {
            let v = s.trim();
            v.parse().map_err(|_| format!("{v:?} is not a number"))
        }
        Err(e) => Err(e.describe()),
    }
}

/// RT throttling should stay on (the default 950000 of 1000000 µs): it is the safety net that
/// leaves 5 % of each CPU to normal tasks if a SCHED_FIFO thread runs away. Off (-1) is a
/// warning, 0 (no time at all for real-time tasks) a failure.
pub fn rt_throttling(f: &Facts) -> Finding {
    const CHECK: &str = "rt-throttling";
    let runtime = match number(&f.rt_runtime_us) {
        Ok(v) => v,
        Err(e) => return Finding::unknown(CHECK, format!("{}: {e}", paths::RT_RUNTIME)),
    };
    let period = number(&f.rt_period_us);
    let restore = "sysctl -w kernel.sched_rt_runtime_us=950000 (persist: kernel.sched_rt_runtime_us = 950000 in /etc/sysctl.d/90-flowcorrect.conf)";
    match runtime {
        -1 => Finding::warn(
            CHECK,
            "sched_rt_runtime_us = -1: nothing throttles SCHED_FIFO; a runaway loop at priority 80 starves everything below it on its CPU, for good",
            restore,
        ),
        0 => Finding::fail(
            CHECK,
            "sched_rt_runtime_us = 0: real-time tasks get no CPU time at all",
            restore,
        ),
        r if r < 0 => Finding::unknown(
            CHECK,
            format!("sched_rt_runtime_us = {r}, expected -1 or a positive number"),
        ),
        r => match period {
            Ok(p) if p > 0 => Finding::ok(
                CHECK,
                format!(
                    "sched_rt_runtime_us = {r} of sched_rt_period_us = {p}: a runaway SCHED_FIFO thread is throttled at {:.0} % of each period, a safety net (the 125 Hz loop needs far less)",
                    100.0 * r as f64 / p as f64
                ),
            ),
            Ok(p) => Finding::unknown(
                CHECK,
                format!("sched_rt_period_us = {p}, expected a positive number"),
            ),
            Err(e) => Finding::unknown(
                CHECK,
                format!("sched_rt_runtime_us = {r}; {}: {e}", paths::RT_PERIOD),
            ),
        },
    }
}

/// The clock source should be the TSC (or, on ARM, the architected timer): `clock_gettime`
/// then stays in the vDSO and costs nanoseconds; `hpet` or `acpi_pm` make it a slow system
/// call, and `kvm-clock` means a VM.
pub fn clocksource(f: &Facts) -> Finding {
    const CHECK: &str = "clocksource";
    let current = match value(&f.clocksource) {
        Some(c) => c.to_owned(),
        None => {
            let e = f.clocksource.as_ref().err().map(|e| e.describe());
            return Finding::unknown(CHECK, e.unwrap_or_default());
        }
    };
    if current == "tsc" || current == "arch_sys_counter" {
        return Finding::ok(CHECK, format!("clocksource {current}"));
    }
    let available = value(&f.clocksource_available).unwrap_or("").to_owned();
    let advice = if available.split_whitespace().any(|c| c == "tsc") {
        format!(
            "echo tsc > {} (boot with clocksource=tsc to keep it; tsc=reliable if the kernel marked it unstable)",
            paths::CLOCKSOURCE
        )
    } else {
        format!(
            "no tsc offered (available: {}): the kernel found the TSC unstable; check the BIOS, or boot with tsc=reliable only if the CPU has an invariant TSC (constant_tsc nonstop_tsc in /proc/cpuinfo)",
            if available.is_empty() {
                "unknown"
            } else {
                &available
            }
        )
    };
    Finding::warn(
        CHECK,
        format!("clocksource {current} (available: {available})"),
        advice,
    )
}

/// DMI vendors of hypervisors (the x86 `hypervisor` flag covers most; DMI also covers VMs that
/// hide it).
const VM_VENDORS: [&str; 7] = [
    "QEMU",
    "VMware",
    "innotek",
    "Xen",
    "Parallels",
    "Bochs",
    "BHYVE",
];

/// A VM cannot keep 8 ms deadlines reliably: the host deschedules its vCPUs for milliseconds.
pub fn virtualization(f: &Facts) -> Finding {
    const CHECK: &str = "virtualization";
    let flag = f.cpuinfo.as_ref().ok().map(|c| {
        c.lines()
            .filter(|l| l.starts_with("flags"))
            .any(|l| l.split_whitespace().any(|w| w == "hypervisor"))
    });
    let vendor = value(&f.sys_vendor).unwrap_or("").to_owned();
    let product = value(&f.product_name).unwrap_or("").to_owned();
    let vm_vendor = VM_VENDORS.iter().any(|v| vendor.starts_with(v))
        || (vendor.starts_with("Microsoft") && product.contains("Virtual Machine"))
        || product == "KVM";
    let mut why = Vec::new();
    if flag == Some(true) {
        why.push(format!("hypervisor flag in {}", paths::CPUINFO));
    }
    if vm_vendor {
        why.push(format!("DMI: {vendor} {product}"));
    }
    if !why.is_empty() {
        return Finding::warn(
            CHECK,
            format!(
                "running in a VM ({}): the host can stall its vCPUs for milliseconds, longer than a cycle",
                why.join("; ")
            ),
            "run the stack on bare metal for the robot; or on an RT host with the vCPUs pinned and isolated and the guest RT too",
        );
    }
    match (&f.cpuinfo, &f.sys_vendor) {
        (Err(a), Err(b)) => Finding::unknown(CHECK, format!("{}; {}", a.describe(), b.describe())),
        _ => Finding::ok(
            CHECK,
            if vendor.is_empty() {
                "no sign of a hypervisor".to_owned()
            } else {
                format!("no sign of a hypervisor (DMI: {vendor} {product})")
            },
        ),
    }
}

/// `timer_migration` 0 keeps timers on the CPU that armed them instead of letting the kernel
/// move them to another CPU (Canonical's real-time tuning advice: timers stay where they
/// were put, off the loop CPU).
pub fn timer_migration(f: &Facts) -> Finding {
    const CHECK: &str = "timer-migration";
    match value(&f.timer_migration) {
        Some("0") => Finding::ok(CHECK, "timer_migration = 0"),
        Some("1") => Finding::warn(
            CHECK,
            "timer_migration = 1: the kernel may move timers between CPUs, onto the loop CPU too",
            "sysctl -w kernel.timer_migration=0 (persist: kernel.timer_migration = 0 in /etc/sysctl.d/90-flowcorrect.conf)",
        ),
        Some(v) => Finding::unknown(CHECK, format!("{} = {v:?}", paths::TIMER_MIGRATION)),
        None => Finding::unknown(
            CHECK,
            f.timer_migration
                .as_ref()
                .err()
                .map(|e| e.describe())
                .unwrap_or_default(),
        ),
    }
}
