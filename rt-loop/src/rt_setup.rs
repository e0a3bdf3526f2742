//! Real-time set-up of the loop thread: memory locking, CPU affinity, SCHED_FIFO priority and a
//! prefaulted stack. Each step is reported; where the OS refuses, the report says so with a
//! clear warning and the loop runs on without it (normal scheduling, unlocked memory).

/// What starts a cycle of the loop.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Deserialize,
    serde::Serialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Pacing {
    /// The loop's own CLOCK_MONOTONIC deadline every 8 ms; the robot's state is polled.
    /// Its phase drifts against the controller's cycle, so the command the controller reads
    /// is 0–8 ms old and, where the two clocks cross, a controller cycle sees two commands
    /// or none. For controllers that cannot be waited on.
    #[default]
    Timer,
    /// The controller's state package: the loop sleeps until it arrives (its deadline is the
    /// watchdog: two periods after the last state, a cycle runs anyway), computes, and sends
    /// at once, one command per controller cycle (what the ROS 2 UR driver does).
    Robot,
}

/// What to ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtConfig {
    /// What starts a cycle: `robot` (the default: the controller's state, as a robot's
    /// driver runs it; over 10 minutes on the simulator 0 cycles without a new command,
    /// against 429 timer-paced) or `timer`. A link that cannot be waited on keeps the timer.
    pub pacing: Pacing,
    /// SCHED_FIFO priority (1–99); 0 keeps normal scheduling.
    pub priority: i32,
    /// CPU to pin the loop thread to; negative keeps the default affinity.
    pub cpu: i32,
    /// Lock all current and future memory (mlockall).
    pub lock_memory: bool,
    /// Stack to touch before the first cycle, KiB.
    pub prefault_stack_kib: usize,
    /// How long before a cycle is due the loop wakes to warm its core, µs (0: it does not).
    /// After 8 ms asleep the core's code and data are out of the CPU's caches and its step
    /// takes about ten times its warm time; the warm-up runs the step on a scratch copy
    /// (discarded) just before the state is due, so the real step finds them cached. A state
    /// that arrives before the warm-up is served at once, without it.
    pub warm_up_us: u32,
    /// Robot pacing: how long before the state is due the loop stops sleeping and polls the
    /// link for it, yielding the CPU between polls, until it comes or as long again after
    /// it was due (then it sleeps on the link as before), µs (0: it sleeps throughout).
    /// A sleeping loop is woken by the kernel when the state arrives (on a virtual machine
    /// an inter-processor interrupt, tens of microseconds); a polling one sees it at its next
    /// poll, about a microsecond. It costs the CPU time of the window (about 1 % of a core
    /// at 50 µs) and no other thread's: each poll yields to any thread of the same priority.
    pub spin_us: u32,
}

/// The warm-up lead of [`RtConfig::warm_up_us`] by default, µs: longer than the step's cold
/// time and the state's usual earliness, short enough that the CPU stays with the loop.
pub const DEFAULT_WARM_UP_US: u32 = 200;

/// The polling window of [`RtConfig::spin_us`] by default, µs: the state's usual lateness
/// against the controller's period on a loaded host is a few tens of microseconds.
pub const DEFAULT_SPIN_US: u32 = 50;

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            pacing: Pacing::Robot,
            priority: 80,
            cpu: -1,
            lock_memory: true,
            prefault_stack_kib: 256,
            warm_up_us: DEFAULT_WARM_UP_US,
            spin_us: DEFAULT_SPIN_US,
        }
    }
}

/// Outcome of one set-up step.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StepOutcome {
    /// Done.
    Applied(String),
    /// Not asked for.
    Skipped(String),
    /// The OS refused; the fallback in effect.
    Refused(String),
}

/// The report of every step, to print before the first cycle.
#[derive(Clone, Debug, Default)]
pub struct RtReport {
    /// (step name, outcome).
    pub steps: Vec<(&'static str, StepOutcome)>,
}

impl RtReport {
    /// Whether any step was refused.
    pub fn degraded(&self) -> bool {
        self.steps
            .iter()
            .any(|(_, o)| matches!(o, StepOutcome::Refused(_)))
    }

    /// One line per step.
    pub fn lines(&self) -> Vec<String> {
        self.steps
            .iter()
            .map(|(name, o)| match o {
                StepOutcome::Applied(m) => format!("rt: {name}: {m}"),
                StepOutcome::Skipped(m) => format!("rt: {name}: skipped ({m})"),
                StepOutcome::Refused(m) => format!("rt: WARNING: {name} refused: {m}"),
            })
            .collect()
    }
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

#[inline(never)]
fn prefault_stack(kib: usize) {
    const CHUNK: usize = 4096;
    fn touch(depth: usize) -> u8 {
        let mut page = [0u8; CHUNK];
        // Volatile writes keep the compiler from eliding the page.
        // SAFETY: `page` is a live local array and the pointer is in bounds.
        unsafe { std::ptr::write_volatile(page.as_mut_ptr(), depth as u8) };
        if depth == 0 {
            // SAFETY: as above.
            unsafe { std::ptr::read_volatile(page.as_ptr()) }
        } else {
            // SAFETY: as above.
            touch(depth - 1).wrapping_add(unsafe { std::ptr::read_volatile(page.as_ptr()) })
        }
    }
    std::hint::black_box(touch(kib * 1024 / CHUNK));
}

/// Applies the set-up to the calling thread (call it from the loop thread, after every
/// allocation the loop needs is made).
pub fn apply(config: &RtConfig) -> RtReport {
    let mut report = RtReport::default();
    report
        .steps
        .push(("mlockall", lock_memory(config.lock_memory)));
    report.steps.push(("affinity", pin_to_cpu(config.cpu)));
    report
        .steps
        .push(("SCHED_FIFO", set_fifo_priority(config.priority)));
    report
        .steps
        .push(("stack", prefault(config.prefault_stack_kib)));
    report
}

/// Locks all current and future memory (mlockall), if asked to.
fn lock_memory(lock: bool) -> StepOutcome {
    if !lock {
        return StepOutcome::Skipped("lock_memory = false".into());
    }
    // SAFETY: mlockall takes flags only and has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        StepOutcome::Applied("current and future memory locked".into())
    } else {
        StepOutcome::Refused(format!("{} (pages may fault in the loop)", os_error()))
    }
}

/// Pins the calling thread to `cpu`; a negative `cpu` keeps the default affinity.
fn pin_to_cpu(cpu: i32) -> StepOutcome {
    if cpu < 0 {
        return StepOutcome::Skipped("cpu < 0".into());
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu as usize, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        StepOutcome::Applied(format!("pinned to CPU {cpu}"))
    } else {
        StepOutcome::Refused(format!("CPU {cpu}: {} (any CPU)", os_error()))
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority` (capped at 99); 0 (or less) leaves
/// the scheduling as it is and reports it.
fn set_fifo_priority(priority: i32) -> StepOutcome {
    if priority <= 0 {
        return StepOutcome::Skipped(format!("priority = 0: {}", current_scheduling()));
    }
    let param = libc::sched_param {
        sched_priority: priority.min(99),
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        StepOutcome::Applied(format!("priority {}", param.sched_priority))
    } else {
        StepOutcome::Refused(format!(
            "priority {}: {} (normal scheduling; run as root or grant CAP_SYS_NICE / rtprio)",
            param.sched_priority,
            os_error()
        ))
    }
}

/// What the calling thread runs at (a parent may have set a real-time policy).
fn current_scheduling() -> String {
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; both calls only read its scheduling settings
    // into `param` (a valid sched_param) or return them.
    let (policy, rc) = unsafe {
        (
            libc::sched_getscheduler(0),
            libc::sched_getparam(0, &mut param),
        )
    };
    match policy {
        libc::SCHED_FIFO if rc == 0 => {
            format!("SCHED_FIFO {}, as started", param.sched_priority)
        }
        libc::SCHED_RR if rc == 0 => format!("SCHED_RR {}, as started", param.sched_priority),
        _ => "normal scheduling".into(),
    }
}

/// Touches `kib` KiB of stack so the loop's first cycles do not fault it in; 0 skips it.
fn prefault(kib: usize) -> StepOutcome {
    if kib == 0 {
        return StepOutcome::Skipped("prefault_stack_kib = 0".into());
    }
    prefault_stack(kib);
    StepOutcome::Applied(format!("{kib} KiB prefaulted"))
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (clock_nanosleep,
/// TIMER_ABSTIME), retrying on signals.
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}
