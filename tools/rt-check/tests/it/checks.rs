//! Every check on fixture machines.

use crate::fixtures::{INTERRUPTS, advice, assert_status, check, finding, generic, on_cpu, tuned};
use rt_check::facts::{NetIface, Rlimit};
use rt_check::{Facts, Options, ReadError, Report, Status};

fn t(s: &str) -> Result<String, ReadError> {
    Ok(s.to_owned())
}

#[test]
fn a_tuned_machine_passes_every_check() {
    let r = Report::new(&tuned(), &Options::default());
    for f in &r.findings {
        assert_status(f, Status::Ok);
        assert!(f.advice.is_none(), "{f:#?}");
    }
    assert_eq!(r.findings.len(), 12);
    assert_eq!(r.loop_cpu, Some(3));
    assert!(!r.has_problems());
}

#[test]
fn a_generic_kernel_is_not_rt_and_says_what_to_install() {
    let f = check(&generic(), "kernel");
    assert_status(&f, Status::Warn);
    assert!(
        f.found.contains("6.1.0-18-amd64 is not PREEMPT_RT"),
        "{}",
        f.found
    );
    assert!(f.found.contains("PREEMPT_DYNAMIC"), "{}", f.found);
    assert!(f.found.contains("no /sys/kernel/realtime"), "{}", f.found);
    let a = advice(&f);
    assert!(a.contains("linux-image-rt-amd64"), "{a}");
    assert!(a.contains("realtime-kernel"), "{a}");
    assert!(a.contains("kernel-rt"), "{a}");
    // Mode unknown: preempt=full is the stop-gap.
    assert!(a.contains("preempt=full"), "{a}");
}

#[test]
fn sys_kernel_realtime_1_is_rt() {
    let mut f = generic();
    f.kernel.realtime = t("1\n");
    let k = check(&f, "kernel");
    assert_status(&k, Status::Ok);
    assert!(k.found.contains("/sys/kernel/realtime = 1"), "{}", k.found);
}

#[test]
fn a_preempt_rt_banner_is_rt_without_sysfs() {
    let mut f = generic();
    f.kernel.version = t("#1 SMP PREEMPT_RT Thu Jan 11 2024\n");
    assert_status(&check(&f, "kernel"), Status::Ok);
    // Only /proc/version readable, an old kernel's spelling.
    f.kernel.version = Err(ReadError::missing("/proc/sys/kernel/version"));
    f.kernel.proc_version = t("Linux version 4.19.0-rt (gcc) #1 SMP PREEMPT RT Mon Jan 1 2019\n");
    assert_status(&check(&f, "kernel"), Status::Ok);
    // A realtime file reading 0 is not RT.
    let mut g = generic();
    g.kernel.realtime = t("0\n");
    assert_status(&check(&g, "kernel"), Status::Warn);
}

#[test]
fn preempt_full_is_reported_as_a_partial_improvement() {
    for how in ["cmdline", "debugfs"] {
        let mut f = generic();
        match how {
            "cmdline" => f.cmdline = t("root=/dev/sda1 ro preempt=full quiet\n"),
            _ => f.kernel.preempt_mode = t("none voluntary (full) lazy\n"),
        }
        let k = check(&f, "kernel");
        assert_status(&k, Status::Warn);
        assert!(k.found.contains("full mode"), "{how}: {}", k.found);
        assert!(
            k.found.contains("partial improvement"),
            "{how}: {}",
            k.found
        );
        assert!(
            !advice(&k).contains("preempt=full"),
            "{how}: {}",
            advice(&k)
        );
    }
    let mut f = generic();
    f.kernel.preempt_mode = t("none (voluntary) full lazy\n");
    let k = check(&f, "kernel");
    assert!(k.found.contains("voluntary mode"), "{}", k.found);
    assert!(advice(&k).contains("preempt=full"));
}

#[test]
fn isolated_and_tickless_loop_cpu_is_ok() {
    let mut f = generic();
    f.cmdline = t("ro quiet isolcpus=1 nohz_full=1\n");
    f.isolated = t("1\n");
    f.nohz_full = t("1\n");
    let i = finding(&f, &on_cpu(1), "isolation");
    assert_status(&i, Status::Ok);
    assert!(
        i.found.starts_with("loop CPU 1 isolated and tickless"),
        "{}",
        i.found
    );
    assert!(i.found.contains("[rt] cpu = 1"), "{}", i.found);
    // The same from the command line alone (sysfs files absent).
    f.isolated = Err(ReadError::missing("/sys/devices/system/cpu/isolated"));
    f.nohz_full = Err(ReadError::missing("/sys/devices/system/cpu/nohz_full"));
    assert_status(&finding(&f, &on_cpu(1), "isolation"), Status::Ok);
    // The loop elsewhere is not isolated.
    assert_status(&finding(&f, &on_cpu(2), "isolation"), Status::Warn);
}

#[test]
fn a_loop_cpu_not_isolated_gets_the_boot_parameters() {
    let i = finding(&generic(), &on_cpu(1), "isolation");
    assert_status(&i, Status::Warn);
    let a = advice(&i);
    assert!(
        a.contains("isolcpus=managed_irq,domain,1 nohz_full=1 rcu_nocbs=1 irqaffinity=0,2-3"),
        "{a}"
    );
    assert!(a.contains("[rt] cpu = 1"), "{a}");
    assert!(a.contains("rt-loop --cpu 1"), "{a}");
}

#[test]
fn isolcpus_flags_are_skipped_and_missing_nohz_full_warns() {
    let mut f = generic();
    f.isolated = Err(ReadError::missing("/sys/devices/system/cpu/isolated"));
    f.cmdline = t("ro isolcpus=managed_irq,domain,2-3\n");
    let i = check(&f, "isolation");
    assert_status(&i, Status::Warn);
    assert!(i.found.contains("isolated: 2-3"), "{}", i.found);
    assert!(advice(&i).contains("nohz_full=3"), "{}", advice(&i));
}

#[test]
fn loop_on_cpu_0_or_offline_cpu() {
    let i = finding(&tuned(), &on_cpu(0), "isolation");
    assert_status(&i, Status::Warn);
    assert!(advice(&i).contains("--cpu 3"), "{}", advice(&i));
    let i = finding(&tuned(), &on_cpu(7), "isolation");
    assert_status(&i, Status::Fail);
    assert!(i.found.contains("not online"), "{}", i.found);
}

#[test]
fn governor_powersave_warns_performance_passes_absent_is_unknown() {
    let g = check(&generic(), "governor");
    assert_status(&g, Status::Warn);
    assert!(g.found.contains("cpu3 powersave"), "{}", g.found);
    assert!(advice(&g).contains("cpupower frequency-set -g performance"));
    assert_status(&check(&tuned(), "governor"), Status::Ok);
    let mut f = tuned();
    f.governors = (0..4)
        .map(|c| {
            (
                c,
                Err(ReadError::missing(&rt_check::facts::paths::governor(c))),
            )
        })
        .collect();
    let g = check(&f, "governor");
    assert_status(&g, Status::Unknown);
    assert!(g.found.contains("no cpufreq"), "{}", g.found);
    assert!(g.found.contains("VM"), "{}", g.found);
}

#[test]
fn one_mixed_governor_warns() {
    let mut f = tuned();
    f.governors[1].1 = t("schedutil\n");
    let g = check(&f, "governor");
    assert_status(&g, Status::Warn);
    assert_eq!(g.found, "not performance: cpu1 schedutil");
}

#[test]
fn smt_on_warns_with_the_sibling() {
    let s = check(&generic(), "smt");
    assert_status(&s, Status::Warn);
    assert!(
        s.found.contains("CPU 3 shares its core with CPU 1"),
        "{}",
        s.found
    );
    let a = advice(&s);
    assert!(
        a.contains("echo off > /sys/devices/system/cpu/smt/control"),
        "{a}"
    );
    assert!(a.contains("nosmt"), "{a}");
    assert_status(&check(&tuned(), "smt"), Status::Ok);
}

#[test]
fn rtprio_below_the_priority_fails_unless_privileged() {
    let r = check(&generic(), "rtprio");
    assert_status(&r, Status::Fail);
    assert!(advice(&r).contains("rtprio 99"), "{}", advice(&r));
    assert!(
        advice(&r).contains("/etc/security/limits.d/"),
        "{}",
        advice(&r)
    );
    assert!(advice(&r).contains("LimitRTPRIO=99"), "{}", advice(&r));

    let mut f = generic();
    f.process.rtprio = Ok(Rlimit {
        soft: Some(50),
        hard: Some(99),
    });
    assert_status(
        &finding(
            &f,
            &Options {
                priority: 40,
                ..Options::default()
            },
            "rtprio",
        ),
        Status::Ok,
    );
    let r = check(&f, "rtprio");
    assert_status(&r, Status::Fail);
    assert!(advice(&r).contains("ulimit -r 80"), "{}", advice(&r));

    // Root: CAP_SYS_NICE (bit 23) in CapEff overrides the limit.
    let mut root = generic();
    root.process.euid = 0;
    root.process.status = t("CapEff:\t000001ffffffffff\n");
    let r = check(&root, "rtprio");
    assert_status(&r, Status::Ok);
    assert!(
        r.found.contains("CAP_SYS_NICE held (CapEff, euid 0)"),
        "{}",
        r.found
    );
    // Root without CAP_SYS_NICE (a container that dropped it) does not.
    root.process.status = t("CapEff:\t00000000007fffff\n");
    assert_status(&check(&root, "rtprio"), Status::Fail);
    // No /proc/self/status: euid 0 stands for the capabilities.
    root.process.status = Err(ReadError::missing("/proc/self/status"));
    let r = check(&root, "rtprio");
    assert_status(&r, Status::Ok);
    assert!(r.found.contains("euid 0"), "{}", r.found);
}

#[test]
fn memlock_must_be_unlimited_or_large() {
    let m = check(&generic(), "memlock");
    assert_status(&m, Status::Fail);
    assert!(m.found.contains("soft 8 MiB"), "{}", m.found);
    assert!(advice(&m).contains("memlock unlimited"), "{}", advice(&m));
    assert!(
        advice(&m).contains("LimitMEMLOCK=infinity"),
        "{}",
        advice(&m)
    );
    let mut f = generic();
    f.process.memlock = Ok(Rlimit {
        soft: Some(2 << 30),
        hard: Some(2 << 30),
    });
    assert_status(&check(&f, "memlock"), Status::Ok);
    assert_status(&check(&tuned(), "memlock"), Status::Ok);
}

#[test]
fn nic_irq_affinity_on_the_loop_cpu_warns() {
    let n = check(&generic(), "nic-irq");
    assert_status(&n, Status::Warn);
    assert!(
        n.found.contains("IRQ 131 (eth0 eth0-TxRx-0) on 0-3"),
        "{}",
        n.found
    );
    let a = advice(&n);
    for irq in [130, 131, 132] {
        assert!(
            a.contains(&format!("echo 0-2 > /proc/irq/{irq}/smp_affinity_list")),
            "{a}"
        );
    }
    // One IRQ on the loop CPU is enough.
    let mut f = tuned();
    f.irq_affinity[2].1 = t("3\n");
    let n = check(&f, "nic-irq");
    assert_status(&n, Status::Warn);
    assert!(n.found.starts_with("IRQ 132"), "{}", n.found);
    assert!(!advice(&n).contains("/proc/irq/131/"), "{}", advice(&n));
}

#[test]
fn nic_irqs_of_a_virtio_nic_are_found_by_queue_name() {
    let mut f = generic();
    f.cpus_online = t("0-1\n");
    f.interrupts = t("           CPU0       CPU1
 37:          0          0 PCI-MSIX-0000:00:03.0   0-edge      virtio2-config
 38:          0       4763 PCI-MSIX-0000:00:03.0   1-edge      virtio2-input.0
 39:       3816          0 PCI-MSIX-0000:00:03.0   2-edge      virtio2-output.0
 41:       1683          0 PCI-MSIX-0000:00:04.0   1-edge      virtio3-rx
");
    f.net = Ok(vec![
        NetIface {
            name: "eth0".into(),
            device: Some("virtio2".into()),
            msi_irqs: vec![],
        },
        NetIface {
            name: "ifb0".into(),
            device: None,
            msi_irqs: vec![],
        },
    ]);
    f.irq_affinity = vec![(38, t("0-1\n")), (39, t("0\n"))];
    let n = check(&f, "nic-irq");
    assert_status(&n, Status::Warn);
    assert_eq!(
        n.found,
        "IRQ 38 (eth0 virtio2-input.0) on 0-1 may run on loop CPU 1"
    );
    assert!(
        advice(&n).starts_with("echo 0 > /proc/irq/38/smp_affinity_list"),
        "{}",
        advice(&n)
    );
}

#[test]
fn nic_option_and_unreadable_affinity() {
    let n = finding(
        &tuned(),
        &Options {
            nic: Some("wlan0".into()),
            ..Options::default()
        },
        "nic-irq",
    );
    assert_status(&n, Status::Unknown);
    assert!(n.found.contains("no interface wlan0"), "{}", n.found);
    let n = finding(
        &tuned(),
        &Options {
            nic: Some("docker0".into()),
            ..Options::default()
        },
        "nic-irq",
    );
    assert_status(&n, Status::Unknown);
    assert!(n.found.contains("only virtual"), "{}", n.found);
    let mut f = tuned();
    f.irq_affinity.retain(|(n, _)| *n != 131);
    let n = check(&f, "nic-irq");
    assert_status(&n, Status::Unknown);
    assert!(
        n.found.contains("/proc/irq/131/smp_affinity_list"),
        "{}",
        n.found
    );
    // The IRQ table itself.
    assert!(INTERRUPTS.contains("eth0-TxRx-1"));
}

#[test]
fn irqbalance_running_warns_with_the_banned_cpu() {
    let b = check(&generic(), "irqbalance");
    assert_status(&b, Status::Warn);
    assert!(
        advice(&b).contains("IRQBALANCE_BANNED_CPULIST=3"),
        "{}",
        advice(&b)
    );
    assert_status(&check(&tuned(), "irqbalance"), Status::Ok);
}

#[test]
fn rt_throttling_off_warns_zero_fails_default_is_a_safety_net() {
    let mut f = tuned();
    f.rt_runtime_us = t("-1\n");
    let r = check(&f, "rt-throttling");
    assert_status(&r, Status::Warn);
    assert!(r.found.contains("nothing throttles"), "{}", r.found);
    assert!(advice(&r).contains("sysctl -w kernel.sched_rt_runtime_us=950000"));
    f.rt_runtime_us = t("0\n");
    assert_status(&check(&f, "rt-throttling"), Status::Fail);
    let r = check(&tuned(), "rt-throttling");
    assert_status(&r, Status::Ok);
    assert!(
        r.found.contains("95 %") && r.found.contains("safety net"),
        "{}",
        r.found
    );
}

#[test]
fn clocksource_other_than_tsc_warns() {
    let mut f = tuned();
    f.clocksource = t("hpet\n");
    let c = check(&f, "clocksource");
    assert_status(&c, Status::Warn);
    assert!(advice(&c).starts_with(
        "echo tsc > /sys/devices/system/clocksource/clocksource0/current_clocksource"
    ));
    f.clocksource = t("kvm-clock\n");
    f.clocksource_available = t("kvm-clock acpi_pm\n");
    let c = check(&f, "clocksource");
    assert_status(&c, Status::Warn);
    assert!(advice(&c).contains("no tsc offered"), "{}", advice(&c));
}

#[test]
fn a_vm_is_told_apart_by_the_hypervisor_flag_or_dmi() {
    let mut f = tuned();
    f.cpuinfo = t("flags\t\t: fpu tsc hypervisor\n");
    let v = check(&f, "virtualization");
    assert_status(&v, Status::Warn);
    assert!(v.found.contains("hypervisor flag"), "{}", v.found);
    let mut f = tuned();
    f.sys_vendor = t("QEMU\n");
    f.product_name = t("Standard PC (Q35 + ICH9, 2009)\n");
    assert_status(&check(&f, "virtualization"), Status::Warn);
    // A Surface laptop is Microsoft hardware, not Hyper-V.
    f.sys_vendor = t("Microsoft Corporation\n");
    f.product_name = t("Surface Laptop 5\n");
    assert_status(&check(&f, "virtualization"), Status::Ok);
    f.product_name = t("Virtual Machine\n");
    assert_status(&check(&f, "virtualization"), Status::Warn);
}

#[test]
fn timer_migration_on_warns() {
    let m = check(&generic(), "timer-migration");
    assert_status(&m, Status::Warn);
    assert!(advice(&m).contains("sysctl -w kernel.timer_migration=0"));
}

#[test]
fn missing_files_are_unknown_and_name_their_path() {
    let r = Report::new(&Facts::unreadable(), &Options::default());
    assert_eq!(r.findings.len(), 12);
    for f in &r.findings {
        assert_status(f, Status::Unknown);
    }
    let expect = [
        ("kernel", "/proc/sys/kernel/version"),
        ("isolation", "/sys/devices/system/cpu/online"),
        ("governor", "/sys/devices/system/cpu/online"),
        ("nic-irq", "/sys/devices/system/cpu/online"),
        ("irqbalance", "/proc"),
        ("rt-throttling", "/proc/sys/kernel/sched_rt_runtime_us"),
        (
            "clocksource",
            "/sys/devices/system/clocksource/clocksource0/current_clocksource",
        ),
        ("virtualization", "/proc/cpuinfo"),
        ("timer-migration", "/proc/sys/kernel/timer_migration"),
        ("rtprio", "getrlimit(RLIMIT_RTPRIO)"),
        ("memlock", "getrlimit(RLIMIT_MEMLOCK)"),
    ];
    for (name, path) in expect {
        let f = r.finding(name).unwrap();
        assert!(f.found.contains(path), "{name}: {}", f.found);
    }
}

#[test]
fn an_unreadable_file_is_unknown_with_the_os_message() {
    let mut f = tuned();
    f.rt_runtime_us = Err(ReadError::failed(
        "/proc/sys/kernel/sched_rt_runtime_us",
        "Permission denied (os error 13)",
    ));
    let r = check(&f, "rt-throttling");
    assert_status(&r, Status::Unknown);
    assert_eq!(
        r.found,
        "/proc/sys/kernel/sched_rt_runtime_us: cannot read /proc/sys/kernel/sched_rt_runtime_us: Permission denied (os error 13)"
    );
    // A missing online list with --cpu given still checks the loop CPU's IRQs.
    let mut f = generic();
    f.cpus_online = Err(ReadError::missing("/sys/devices/system/cpu/online"));
    let n = finding(&f, &on_cpu(3), "nic-irq");
    assert_status(&n, Status::Warn);
    // Garbage is not a panic.
    let mut f = tuned();
    f.cpus_online = t("zero-three\n");
    f.rt_runtime_us = t("lots\n");
    f.interrupts = t("garbage\n\n 12 no colon\n99:\n");
    let r = Report::new(&f, &Options::default());
    assert_status(r.finding("isolation").unwrap(), Status::Unknown);
    assert_status(r.finding("rt-throttling").unwrap(), Status::Unknown);
}

#[test]
fn text_and_json_reports() {
    let r = Report::new(&generic(), &Options::default());
    let text = r.text();
    assert!(
        text.starts_with("rt-check: loop CPU 3 (online CPUs 0-3), SCHED_FIFO priority 80\n"),
        "{text}"
    );
    assert!(
        text.contains("[WARN]    kernel           6.1.0-18-amd64 is not PREEMPT_RT"),
        "{text}"
    );
    assert!(
        text.contains("fix: install and boot a PREEMPT_RT kernel"),
        "{text}"
    );
    assert!(text.ends_with("summary: 3 ok, 7 warn, 2 fail, 0 unknown; advice only, exit 0 (--strict exits 1 on any warn or fail)\n"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&r.json()).unwrap();
    assert_eq!(v["loop_cpu"], 3);
    assert_eq!(v["findings"][0]["check"], "kernel");
    assert_eq!(v["findings"][0]["status"], "warn");
    assert_eq!(v["summary"]["fail"], 2);
    assert!(
        v["findings"][0]["advice"]
            .as_str()
            .unwrap()
            .contains("linux-image-rt-amd64")
    );
}
