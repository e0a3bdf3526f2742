//! Fixture machines built from the texts their files hold.

use rt_check::facts::{KernelFacts, NetIface, ProcessFacts, Rlimit};
use rt_check::{Facts, Finding, Options, Report, Status};

fn t(s: &str) -> Result<String, rt_check::ReadError> {
    Ok(s.to_owned())
}

/// `/proc/interrupts` of a 4-CPU machine with an Intel NIC (`eth0`, 2 queues) and a disk.
pub const INTERRUPTS: &str = "            CPU0       CPU1       CPU2       CPU3
   0:         40          0          0          0  IR-IO-APIC    2-edge      timer
 125:          0       9120          0          0  IR-PCI-MSI 524288-edge      nvme0q1
 130:       1000          0          0          0  IR-PCI-MSI 1048576-edge      eth0
 131:          0       5000          0          0  IR-PCI-MSI 1048577-edge      eth0-TxRx-0
 132:          0          0       5000          0  IR-PCI-MSI 1048578-edge      eth0-TxRx-1
 NMI:          0          0          0          0   Non-maskable interrupts
";

/// A machine set up as rt-loop wants it: PREEMPT_RT, CPU 3 isolated and tickless, the
/// performance governor, SMT off, unlimited limits, the NIC's IRQs on CPUs 0-2, no
/// irqbalance, default throttling, the TSC, bare metal, no timer migration.
pub fn tuned() -> Facts {
    let mut f = Facts::unreadable();
    f.kernel = KernelFacts {
        realtime: t("1\n"),
        release: t("6.1.0-18-rt-amd64\n"),
        version: t("#1 SMP PREEMPT_RT Debian 6.1.76-1 (2024-02-01)\n"),
        proc_version: t(
            "Linux version 6.1.0-18-rt-amd64 (debian-kernel@lists.debian.org) #1 SMP PREEMPT_RT Debian 6.1.76-1 (2024-02-01)\n",
        ),
        preempt_mode: Err(rt_check::ReadError::missing(
            "/sys/kernel/debug/sched/preempt",
        )),
    };
    f.cmdline = t(
        "BOOT_IMAGE=/boot/vmlinuz-6.1.0-18-rt-amd64 root=UUID=0b1c ro quiet isolcpus=managed_irq,domain,3 nohz_full=3 rcu_nocbs=3 irqaffinity=0-2\n",
    );
    f.cpus_online = t("0-3\n");
    f.isolated = t("3\n");
    f.nohz_full = t("3\n");
    f.governors = (0..4).map(|c| (c, t("performance\n"))).collect();
    f.smt_active = t("0\n");
    f.smt_control = t("off\n");
    f.thread_siblings = (0..4).map(|c| (c, t(&format!("{c}\n")))).collect();
    f.process = ProcessFacts {
        euid: 1000,
        rtprio: Ok(Rlimit {
            soft: Some(99),
            hard: Some(99),
        }),
        memlock: Ok(Rlimit {
            soft: None,
            hard: None,
        }),
        status: t("Name:\trt-check\nCapEff:\t0000000000000000\n"),
    };
    f.net = Ok(vec![
        NetIface {
            name: "docker0".into(),
            device: None,
            msi_irqs: vec![],
        },
        NetIface {
            name: "eth0".into(),
            device: Some("0000:03:00.0".into()),
            msi_irqs: vec![130, 131, 132],
        },
    ]);
    f.interrupts = t(INTERRUPTS);
    f.irq_affinity = vec![(130, t("0-2\n")), (131, t("0-2\n")), (132, t("0-2\n"))];
    f.processes = Ok(vec!["systemd".into(), "sshd".into(), "rt-loop".into()]);
    f.rt_runtime_us = t("950000\n");
    f.rt_period_us = t("1000000\n");
    f.clocksource = t("tsc\n");
    f.clocksource_available = t("tsc hpet acpi_pm \n");
    f.sys_vendor = t("Dell Inc.\n");
    f.product_name = t("Precision 3660\n");
    f.cpuinfo =
        t("processor\t: 0\nflags\t\t: fpu vme de pse tsc msr pae constant_tsc nonstop_tsc\n");
    f.timer_migration = t("0\n");
    f
}

/// [`tuned`] on a generic distribution kernel: PREEMPT_DYNAMIC, nothing isolated, the
/// powersave governor, SMT on, a normal user's default limits, the NIC on every CPU.
pub fn generic() -> Facts {
    let mut f = tuned();
    f.kernel.realtime = Err(rt_check::ReadError::missing("/sys/kernel/realtime"));
    f.kernel.release = t("6.1.0-18-amd64\n");
    f.kernel.version = t("#1 SMP PREEMPT_DYNAMIC Debian 6.1.76-1 (2024-02-01)\n");
    f.kernel.proc_version = t(
        "Linux version 6.1.0-18-amd64 (debian-kernel@lists.debian.org) #1 SMP PREEMPT_DYNAMIC Debian 6.1.76-1 (2024-02-01)\n",
    );
    f.cmdline = t("BOOT_IMAGE=/boot/vmlinuz-6.1.0-18-amd64 root=UUID=0b1c ro quiet\n");
    f.isolated = t("\n");
    f.nohz_full = t("(null)\n");
    f.governors = (0..4).map(|c| (c, t("powersave\n"))).collect();
    f.smt_active = t("1\n");
    f.smt_control = t("on\n");
    f.thread_siblings = vec![
        (0, t("0,2\n")),
        (1, t("1,3\n")),
        (2, t("0,2\n")),
        (3, t("1,3\n")),
    ];
    f.process.rtprio = Ok(Rlimit {
        soft: Some(0),
        hard: Some(0),
    });
    f.process.memlock = Ok(Rlimit {
        soft: Some(8 << 20),
        hard: Some(8 << 20),
    });
    f.irq_affinity = vec![(130, t("0-3\n")), (131, t("0-3\n")), (132, t("0-3\n"))];
    f.processes = Ok(vec!["systemd".into(), "irqbalance".into()]);
    f.timer_migration = t("1\n");
    f
}

/// The finding of check `name` on `facts` with `opts`.
pub fn finding(facts: &Facts, opts: &Options, name: &str) -> Finding {
    Report::new(facts, opts)
        .finding(name)
        .cloned()
        .unwrap_or_else(|| panic!("no finding {name}"))
}

/// The finding of check `name` with the default options (loop on the last CPU, priority 80).
pub fn check(facts: &Facts, name: &str) -> Finding {
    finding(facts, &Options::default(), name)
}

/// Options with the loop on `cpu`.
pub fn on_cpu(cpu: u32) -> Options {
    Options {
        cpu: Some(cpu),
        ..Options::default()
    }
}

/// Asserts `f` has `status`, printing the finding when it has not.
#[track_caller]
pub fn assert_status(f: &Finding, status: Status) {
    assert_eq!(f.status, status, "{f:#?}");
}

/// The advice of `f`, which must have some.
#[track_caller]
pub fn advice(f: &Finding) -> &str {
    f.advice
        .as_deref()
        .unwrap_or_else(|| panic!("no advice: {f:#?}"))
}
