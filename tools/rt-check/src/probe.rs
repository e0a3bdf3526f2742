//! The one place that reads the machine: `/proc`, `/sys` and the process's limits, into
//! [`Facts`]. Every read that fails is kept as a [`ReadError`] naming its path; nothing here
//! panics on a missing or odd file.

use std::fs;
use std::io::ErrorKind;
use std::path::Path;

use crate::cpulist::CpuSet;
use crate::facts::{Facts, KernelFacts, NetIface, ProcessFacts, ReadError, Rlimit, Text, paths};
use crate::irqs::nic_irqs;

/// Reads everything the checks need from this machine.
pub fn probe() -> Facts {
    let cpus_online = read(paths::CPUS_ONLINE);
    let online: Vec<u32> = cpus_online
        .as_ref()
        .ok()
        .and_then(|t| CpuSet::parse(t).ok())
        .map(|s| s.iter().collect())
        .unwrap_or_default();
    let net = net_ifaces();
    let interrupts = read(paths::INTERRUPTS);
    let irq_affinity = match (&interrupts, &net) {
        (Ok(table), Ok(ifaces)) => nic_irqs(table, ifaces)
            .into_iter()
            .map(|i| (i.irq, read(&paths::irq_affinity(i.irq))))
            .collect(),
        _ => Vec::new(),
    };
    Facts {
        kernel: KernelFacts {
            realtime: read(paths::REALTIME),
            release: read(paths::OSRELEASE),
            version: read(paths::KERNEL_VERSION),
            proc_version: read(paths::PROC_VERSION),
            preempt_mode: read(paths::PREEMPT_MODE),
        },
        cmdline: read(paths::CMDLINE),
        cpus_online,
        isolated: read(paths::ISOLATED),
        nohz_full: read(paths::NOHZ_FULL),
        governors: online
            .iter()
            .map(|&c| (c, read(&paths::governor(c))))
            .collect(),
        smt_active: read(paths::SMT_ACTIVE),
        smt_control: read(paths::SMT_CONTROL),
        thread_siblings: online
            .iter()
            .map(|&c| (c, read(&paths::thread_siblings(c))))
            .collect(),
        process: process_facts(),
        net,
        interrupts,
        irq_affinity,
        processes: process_names(),
        rt_runtime_us: read(paths::RT_RUNTIME),
        rt_period_us: read(paths::RT_PERIOD),
        clocksource: read(paths::CLOCKSOURCE),
        clocksource_available: read(paths::CLOCKSOURCE_AVAILABLE),
        sys_vendor: read(paths::SYS_VENDOR),
        product_name: read(paths::PRODUCT_NAME),
        cpuinfo: read(paths::CPUINFO),
        timer_migration: read(paths::TIMER_MIGRATION),
    }
}

/// The online CPUs of this machine (for `--units` without `--cpus`).
pub fn online_cpus() -> Result<CpuSet, String> {
    let text = read(paths::CPUS_ONLINE).map_err(|e| e.describe())?;
    CpuSet::parse(&text).map_err(|e| format!("{}: {e}", paths::CPUS_ONLINE))
}

/// The text of `path`, or why it could not be read.
fn read(path: &str) -> Text {
    fs::read_to_string(path).map_err(|e| io_error(path, &e))
}

fn io_error(path: &str, e: &std::io::Error) -> ReadError {
    if e.kind() == ErrorKind::NotFound {
        ReadError::missing(path)
    } else {
        ReadError::failed(path, &e.to_string())
    }
}

/// The interfaces in `/sys/class/net` but `lo`, sorted by name, with their device and MSI
/// IRQs.
fn net_ifaces() -> Result<Vec<NetIface>, ReadError> {
    let dir = fs::read_dir(paths::NET).map_err(|e| io_error(paths::NET, &e))?;
    let mut ifaces: Vec<NetIface> = dir
        .filter_map(Result::ok)
        .filter_map(|entry| entry.file_name().into_string().ok())
        .filter(|name| name != "lo")
        .map(|name| {
            let base = Path::new(paths::NET).join(&name);
            let device = fs::read_link(base.join("device"))
                .ok()
                .and_then(|t| t.file_name().map(|f| f.to_string_lossy().into_owned()));
            let mut msi_irqs: Vec<u32> = fs::read_dir(base.join("device/msi_irqs"))
                .map(|d| {
                    d.filter_map(Result::ok)
                        .filter_map(|e| e.file_name().to_str()?.parse().ok())
                        .collect()
                })
                .unwrap_or_default();
            msi_irqs.sort_unstable();
            NetIface {
                name,
                device,
                msi_irqs,
            }
        })
        .collect();
    ifaces.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(ifaces)
}

/// The `comm` of every process in `/proc` (processes that exit while being read are
/// skipped).
fn process_names() -> Result<Vec<String>, ReadError> {
    let dir = fs::read_dir(paths::PROC).map_err(|e| io_error(paths::PROC, &e))?;
    Ok(dir
        .filter_map(Result::ok)
        .filter(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.bytes().all(|b| b.is_ascii_digit()))
        })
        .filter_map(|e| fs::read_to_string(e.path().join("comm")).ok())
        .map(|c| c.trim_end().to_owned())
        .collect())
}

/// This process's effective user, RLIMIT_RTPRIO, RLIMIT_MEMLOCK and capabilities.
fn process_facts() -> ProcessFacts {
    let get = |resource| {
        let mut rl = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: `rl` is a valid, writable rlimit for getrlimit to fill; the resource is one
        // of libc's RLIMIT_* constants.
        let rc = unsafe { libc::getrlimit(resource, &mut rl) };
        if rc == 0 {
            Ok(Rlimit {
                soft: finite(rl.rlim_cur),
                hard: finite(rl.rlim_max),
            })
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let euid = unsafe { libc::geteuid() };
    ProcessFacts {
        euid,
        rtprio: get(libc::RLIMIT_RTPRIO),
        memlock: get(libc::RLIMIT_MEMLOCK),
        status: read(paths::SELF_STATUS),
    }
}

/// `None` for RLIM_INFINITY.
#[allow(clippy::useless_conversion)] // rlim_t is u64 on 64-bit Linux, u32 elsewhere.
fn finite(v: libc::rlim_t) -> Option<u64> {
    (v != libc::RLIM_INFINITY).then(|| u64::from(v))
}
