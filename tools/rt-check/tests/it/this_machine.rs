//! The real probe on the machine the tests run on.

use rt_check::{Options, Report, Status};

/// Whether this machine runs PREEMPT_RT, read straight from the kernel (not through
/// rt-check): `/sys/kernel/realtime` is 1, or `uname -v` names PREEMPT_RT.
fn kernel_is_rt() -> bool {
    let realtime = std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|s| s.trim() == "1");
    let uname_v = std::fs::read_to_string("/proc/sys/kernel/version")
        .or_else(|_| std::fs::read_to_string("/proc/version"))
        .expect("kernel version unreadable");
    realtime || uname_v.split_whitespace().any(|w| w == "PREEMPT_RT")
}

#[test]
fn the_real_probe_tells_the_kernel_as_it_is() {
    let report = Report::new(&rt_check::probe::probe(), &Options::default());
    let kernel = report.finding("kernel").unwrap();
    if kernel_is_rt() {
        assert_eq!(kernel.status, Status::Ok, "{kernel:#?}");
    } else {
        // The development machine (and CI) run a generic kernel: it must say so.
        assert_eq!(kernel.status, Status::Warn, "{kernel:#?}");
        assert!(
            kernel.found.contains("is not PREEMPT_RT"),
            "{}",
            kernel.found
        );
        assert!(
            kernel
                .advice
                .as_deref()
                .unwrap_or("")
                .contains("PREEMPT_RT kernel")
        );
    }
    assert_eq!(report.findings.len(), 12);
    // Known facts here, whatever the machine: the online CPUs and the loop CPU among them.
    let online = std::fs::read_to_string("/sys/devices/system/cpu/online").unwrap();
    assert_eq!(report.online_cpus.as_deref(), Some(online.trim()));
    println!("{}", report.text());
}
