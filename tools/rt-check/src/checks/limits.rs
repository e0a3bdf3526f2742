//! RLIMIT_RTPRIO and RLIMIT_MEMLOCK: may rt-loop, started like this process, switch to
//! SCHED_FIFO at its priority and lock its memory?

use crate::facts::{Facts, Rlimit};
use crate::finding::{Finding, Options};

/// CAP_IPC_LOCK: `mlockall` beyond RLIMIT_MEMLOCK.
const CAP_IPC_LOCK: u32 = 14;
/// CAP_SYS_NICE: SCHED_FIFO beyond RLIMIT_RTPRIO.
const CAP_SYS_NICE: u32 = 23;

/// Where the limits are raised for a login session and for the units.
const RAISE: &str = "in /etc/security/limits.d/99-flowcorrect.conf, then log in again; \
    under systemd the rt-loop unit's LimitRTPRIO=99 and LimitMEMLOCK=infinity do it \
    (rt-check --units DIR writes it)";

/// Whether the process holds capability `cap`: from `CapEff:` in `/proc/self/status`, or,
/// where that is unreadable, from being root; the `&str` says which.
fn holds(f: &Facts, cap: u32) -> (bool, &'static str) {
    let eff = f.process.status.as_ref().ok().and_then(|s| {
        let line = s.lines().find_map(|l| l.strip_prefix("CapEff:"))?;
        u64::from_str_radix(line.trim(), 16).ok()
    });
    match eff {
        Some(bits) => (bits & (1 << cap) != 0, "CapEff"),
        None => (f.process.euid == 0, "euid 0"),
    }
}

fn limit_text(l: &Rlimit, unit: impl Fn(u64) -> String) -> String {
    let show = |v: Option<u64>| v.map_or_else(|| "unlimited".to_owned(), &unit);
    format!("soft {}, hard {}", show(l.soft), show(l.hard))
}

/// RLIMIT_RTPRIO must allow `--priority` (rt-loop's SCHED_FIFO priority), unless the process
/// holds CAP_SYS_NICE (root), which overrides it.
pub fn rtprio(f: &Facts, opts: &Options) -> Finding {
    const CHECK: &str = "rtprio";
    let p = u64::from(opts.priority);
    let (cap, how) = holds(f, CAP_SYS_NICE);
    let privileged = || {
        format!(
            "CAP_SYS_NICE held ({how}, euid {}): SCHED_FIFO {p} is allowed whatever the limit; a non-root service needs LimitRTPRIO",
            f.process.euid
        )
    };
    match &f.process.rtprio {
        Ok(l) if l.soft.is_none_or(|s| s >= p) => Finding::ok(
            CHECK,
            format!(
                "RLIMIT_RTPRIO {} allows priority {p}",
                limit_text(l, |v| v.to_string())
            ),
        ),
        Ok(l) if cap => Finding::ok(
            CHECK,
            format!(
                "RLIMIT_RTPRIO {}; {}",
                limit_text(l, |v| v.to_string()),
                privileged()
            ),
        ),
        Ok(l) => {
            let now = if l.hard.is_none_or(|h| h >= p) {
                format!(
                    "`ulimit -r {p}` raises it in this shell (the hard limit allows it); for good: "
                )
            } else {
                String::new()
            };
            Finding::fail(
                CHECK,
                format!(
                    "RLIMIT_RTPRIO {} is below priority {p}: rt-loop started from here falls back to normal scheduling",
                    limit_text(l, |v| v.to_string())
                ),
                format!("{now}add `<user> - rtprio 99` {RAISE}"),
            )
        }
        Err(e) if cap => Finding::ok(
            CHECK,
            format!("getrlimit(RLIMIT_RTPRIO): {e}; {}", privileged()),
        ),
        Err(e) => Finding::unknown(CHECK, format!("getrlimit(RLIMIT_RTPRIO): {e}")),
    }
}

fn bytes(v: u64) -> String {
    const MIB: u64 = 1 << 20;
    if v >= MIB && v.is_multiple_of(MIB) {
        format!("{} MiB", v / MIB)
    } else if v >= 1024 && v.is_multiple_of(1024) {
        format!("{} KiB", v / 1024)
    } else {
        format!("{v} B")
    }
}

/// RLIMIT_MEMLOCK must be unlimited (or at least `--memlock-mib`): rt-loop calls
/// `mlockall(MCL_CURRENT | MCL_FUTURE)`, which is refused when its memory exceeds the limit
/// and makes later allocations beyond it fail. CAP_IPC_LOCK (root) overrides it.
pub fn memlock(f: &Facts, opts: &Options) -> Finding {
    const CHECK: &str = "memlock";
    let need = opts.memlock_mib.saturating_mul(1 << 20);
    let (cap, how) = holds(f, CAP_IPC_LOCK);
    let privileged = || {
        format!(
            "CAP_IPC_LOCK held ({how}, euid {}): mlockall is not limited; a non-root service needs LimitMEMLOCK=infinity",
            f.process.euid
        )
    };
    match &f.process.memlock {
        Ok(l) if l.soft.is_none() => {
            Finding::ok(CHECK, format!("RLIMIT_MEMLOCK {}", limit_text(l, bytes)))
        }
        Ok(l) if cap => Finding::ok(
            CHECK,
            format!("RLIMIT_MEMLOCK {}; {}", limit_text(l, bytes), privileged()),
        ),
        Ok(l) if l.soft.is_some_and(|s| s >= need) => Finding::ok(
            CHECK,
            format!(
                "RLIMIT_MEMLOCK {} (at least {}; allocations beyond it fail once memory is locked, unlimited is safer)",
                limit_text(l, bytes),
                bytes(need)
            ),
        ),
        Ok(l) => Finding::fail(
            CHECK,
            format!(
                "RLIMIT_MEMLOCK {} is below {}: rt-loop's mlockall is refused and its pages may fault in the loop",
                limit_text(l, bytes),
                bytes(need)
            ),
            format!("add `<user> - memlock unlimited` {RAISE}"),
        ),
        Err(e) if cap => Finding::ok(
            CHECK,
            format!("getrlimit(RLIMIT_MEMLOCK): {e}; {}", privileged()),
        ),
        Err(e) => Finding::unknown(CHECK, format!("getrlimit(RLIMIT_MEMLOCK): {e}")),
    }
}
