//! What the checks look at: the text of the files they read (or why a read failed), the
//! process's resource limits and effective user. [`crate::probe::probe`] fills it on a real
//! machine; tests build one from fixture texts.

/// The text of one file, or why it could not be read.
pub type Text = Result<String, ReadError>;

/// A file (or directory) that could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReadError {
    /// The path that was read.
    pub path: String,
    /// Whether it does not exist (for some files, absence is itself the answer: no
    /// `/sys/kernel/realtime` on a kernel without PREEMPT_RT, no `cpufreq` in most VMs).
    pub not_found: bool,
    /// The OS's message.
    pub message: String,
}

impl ReadError {
    /// `path` does not exist.
    pub fn missing(path: &str) -> Self {
        Self {
            path: path.to_owned(),
            not_found: true,
            message: "no such file or directory".to_owned(),
        }
    }

    /// `path` exists (or may) but reading it failed with `message`.
    pub fn failed(path: &str, message: &str) -> Self {
        Self {
            path: path.to_owned(),
            not_found: false,
            message: message.to_owned(),
        }
    }

    /// `path: message`, for a finding's text.
    pub fn describe(&self) -> String {
        format!("cannot read {}: {}", self.path, self.message)
    }
}

/// One resource limit (soft and hard); `None` is unlimited (`RLIM_INFINITY`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rlimit {
    /// The limit in force.
    pub soft: Option<u64>,
    /// The most the process may raise `soft` to without privilege.
    pub hard: Option<u64>,
}

/// Kernel identification.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KernelFacts {
    /// `/sys/kernel/realtime`: `1` on a PREEMPT_RT kernel, absent otherwise.
    pub realtime: Text,
    /// `/proc/sys/kernel/osrelease` (`uname -r`).
    pub release: Text,
    /// `/proc/sys/kernel/version` (`uname -v`: `#1 SMP PREEMPT_RT …`, `#1 SMP PREEMPT_DYNAMIC …`).
    pub version: Text,
    /// `/proc/version`, the fallback when `/proc/sys` is not mounted.
    pub proc_version: Text,
    /// `/sys/kernel/debug/sched/preempt` (`none voluntary (full) lazy`): the dynamic preemption
    /// mode in force, readable only with debugfs mounted and as root.
    pub preempt_mode: Text,
}

/// The process's limits and privileges (the shell rt-check runs in stands for the one that
/// would start rt-loop by hand; systemd units set their own).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProcessFacts {
    /// Effective user id.
    pub euid: u32,
    /// RLIMIT_RTPRIO (the highest SCHED_FIFO priority allowed without CAP_SYS_NICE), or the
    /// error of `getrlimit`.
    pub rtprio: Result<Rlimit, String>,
    /// RLIMIT_MEMLOCK in bytes (what `mlockall` may lock without CAP_IPC_LOCK).
    pub memlock: Result<Rlimit, String>,
    /// `/proc/self/status` (its `CapEff:` line says whether CAP_SYS_NICE and CAP_IPC_LOCK
    /// are held).
    pub status: Text,
}

/// One network interface from `/sys/class/net`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NetIface {
    /// Interface name (`eth0`, `enp3s0`).
    pub name: String,
    /// The last component of its `device` link (`virtio2`, `0000:03:00.0`); `None` for
    /// virtual interfaces (bridges, `veth`, `ifb`), which have no IRQs.
    pub device: Option<String>,
    /// IRQ numbers from `device/msi_irqs` (PCI NICs whose IRQ names do not carry the
    /// interface name); empty when absent.
    pub msi_irqs: Vec<u32>,
}

/// Everything the checks read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Facts {
    /// Kernel identification.
    pub kernel: KernelFacts,
    /// `/proc/cmdline`.
    pub cmdline: Text,
    /// `/sys/devices/system/cpu/online`.
    pub cpus_online: Text,
    /// `/sys/devices/system/cpu/isolated` (CPUs out of the scheduler's domains: `isolcpus=`).
    pub isolated: Text,
    /// `/sys/devices/system/cpu/nohz_full` (absent without CONFIG_NO_HZ_FULL).
    pub nohz_full: Text,
    /// `(cpu, /sys/devices/system/cpu/cpuN/cpufreq/scaling_governor)` per online CPU.
    pub governors: Vec<(u32, Text)>,
    /// `/sys/devices/system/cpu/smt/active` (`1` when sibling hyperthreads are online).
    pub smt_active: Text,
    /// `/sys/devices/system/cpu/smt/control` (`on`, `off`, `forceoff`, `notsupported`, …).
    pub smt_control: Text,
    /// `(cpu, /sys/devices/system/cpu/cpuN/topology/thread_siblings_list)` per online CPU.
    pub thread_siblings: Vec<(u32, Text)>,
    /// Limits and privileges of this process.
    pub process: ProcessFacts,
    /// The interfaces in `/sys/class/net` (`lo` left out).
    pub net: Result<Vec<NetIface>, ReadError>,
    /// `/proc/interrupts`.
    pub interrupts: Text,
    /// `(irq, /proc/irq/N/smp_affinity_list)` for the NIC IRQs found in `/proc/interrupts`.
    pub irq_affinity: Vec<(u32, Text)>,
    /// The `comm` of every process in `/proc` (to see whether irqbalance runs).
    pub processes: Result<Vec<String>, ReadError>,
    /// `/proc/sys/kernel/sched_rt_runtime_us`.
    pub rt_runtime_us: Text,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub rt_period_us: Text,
    /// `/sys/devices/system/clocksource/clocksource0/current_clocksource`.
    pub clocksource: Text,
    /// `/sys/devices/system/clocksource/clocksource0/available_clocksource`.
    pub clocksource_available: Text,
    /// `/sys/class/dmi/id/sys_vendor` (absent in VMs without DMI and on most ARM boards).
    pub sys_vendor: Text,
    /// `/sys/class/dmi/id/product_name`.
    pub product_name: Text,
    /// `/proc/cpuinfo` (its `flags` carry `hypervisor` inside a VM on x86).
    pub cpuinfo: Text,
    /// `/proc/sys/kernel/timer_migration`.
    pub timer_migration: Text,
}

impl Facts {
    /// Facts where every file is missing and no limit could be read: the start of a fixture
    /// (tests set the fields they are about).
    pub fn unreadable() -> Self {
        let m = |p: &str| Err(ReadError::missing(p));
        Self {
            kernel: KernelFacts {
                realtime: m(paths::REALTIME),
                release: m(paths::OSRELEASE),
                version: m(paths::KERNEL_VERSION),
                proc_version: m(paths::PROC_VERSION),
                preempt_mode: m(paths::PREEMPT_MODE),
            },
            cmdline: m(paths::CMDLINE),
            cpus_online: m(paths::CPUS_ONLINE),
            isolated: m(paths::ISOLATED),
            nohz_full: m(paths::NOHZ_FULL),
            governors: Vec::new(),
            smt_active: m(paths::SMT_ACTIVE),
            smt_control: m(paths::SMT_CONTROL),
            thread_siblings: Vec::new(),
            process: ProcessFacts {
                euid: u32::MAX,
                rtprio: Err("not read".to_owned()),
                memlock: Err("not read".to_owned()),
                status: m(paths::SELF_STATUS),
            },
            net: Err(ReadError::missing(paths::NET)),
            interrupts: m(paths::INTERRUPTS),
            irq_affinity: Vec::new(),
            processes: Err(ReadError::missing(paths::PROC)),
            rt_runtime_us: m(paths::RT_RUNTIME),
            rt_period_us: m(paths::RT_PERIOD),
            clocksource: m(paths::CLOCKSOURCE),
            clocksource_available: m(paths::CLOCKSOURCE_AVAILABLE),
            sys_vendor: m(paths::SYS_VENDOR),
            product_name: m(paths::PRODUCT_NAME),
            cpuinfo: m(paths::CPUINFO),
            timer_migration: m(paths::TIMER_MIGRATION),
        }
    }
}

/// The paths read, named once for the probe, the findings and the fixtures.
pub mod paths {
    /// PREEMPT_RT flag.
    pub const REALTIME: &str = "/sys/kernel/realtime";
    /// `uname -r`.
    pub const OSRELEASE: &str = "/proc/sys/kernel/osrelease";
    /// `uname -v`.
    pub const KERNEL_VERSION: &str = "/proc/sys/kernel/version";
    /// Kernel banner.
    pub const PROC_VERSION: &str = "/proc/version";
    /// Dynamic preemption mode (debugfs).
    pub const PREEMPT_MODE: &str = "/sys/kernel/debug/sched/preempt";
    /// Boot parameters.
    pub const CMDLINE: &str = "/proc/cmdline";
    /// Online CPUs.
    pub const CPUS_ONLINE: &str = "/sys/devices/system/cpu/online";
    /// Isolated CPUs.
    pub const ISOLATED: &str = "/sys/devices/system/cpu/isolated";
    /// Tickless CPUs.
    pub const NOHZ_FULL: &str = "/sys/devices/system/cpu/nohz_full";
    /// SMT state.
    pub const SMT_ACTIVE: &str = "/sys/devices/system/cpu/smt/active";
    /// SMT switch.
    pub const SMT_CONTROL: &str = "/sys/devices/system/cpu/smt/control";
    /// This process's status.
    pub const SELF_STATUS: &str = "/proc/self/status";
    /// Network interfaces.
    pub const NET: &str = "/sys/class/net";
    /// IRQ table.
    pub const INTERRUPTS: &str = "/proc/interrupts";
    /// Process table.
    pub const PROC: &str = "/proc";
    /// RT throttling budget.
    pub const RT_RUNTIME: &str = "/proc/sys/kernel/sched_rt_runtime_us";
    /// RT throttling period.
    pub const RT_PERIOD: &str = "/proc/sys/kernel/sched_rt_period_us";
    /// Clock source in use.
    pub const CLOCKSOURCE: &str =
        "/sys/devices/system/clocksource/clocksource0/current_clocksource";
    /// Clock sources offered.
    pub const CLOCKSOURCE_AVAILABLE: &str =
        "/sys/devices/system/clocksource/clocksource0/available_clocksource";
    /// DMI vendor.
    pub const SYS_VENDOR: &str = "/sys/class/dmi/id/sys_vendor";
    /// DMI product.
    pub const PRODUCT_NAME: &str = "/sys/class/dmi/id/product_name";
    /// CPU flags.
    pub const CPUINFO: &str = "/proc/cpuinfo";
    /// Timer migration switch.
    pub const TIMER_MIGRATION: &str = "/proc/sys/kernel/timer_migration";

    /// `/sys/devices/system/cpu/cpuN/cpufreq/scaling_governor`.
    pub fn governor(cpu: u32) -> String {
        format!("/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor")
    }

    /// `/sys/devices/system/cpu/cpuN/topology/thread_siblings_list`.
    pub fn thread_siblings(cpu: u32) -> String {
        format!("/sys/devices/system/cpu/cpu{cpu}/topology/thread_siblings_list")
    }

    /// `/proc/irq/N/smp_affinity_list`.
    pub fn irq_affinity(irq: u32) -> String {
        format!("/proc/irq/{irq}/smp_affinity_list")
    }
}
