//! Whether the machine held real-time threads off: a thread of the demo at rt-loop's
//! SCHED_FIFO priority wakes every control period on an absolute deadline and keeps the
//! latest wake-up it saw ([`HostStallMeter`]); the story reads it between polls into a
//! [`StallWindow`] and asks, when rt-loop stopped by itself, how late a SCHED_FIFO thread
//! could start in the seconds before (a virtual machine whose CPUs the host takes away for
//! tens of milliseconds stops the simulator's controller thread too, and rt-loop rightly
//! stops on stale robot state).
//!
//! The meter is the story's evidence per try; `cyclictest` beside the whole story stays the
//! reference the report holds rt-loop's wake-ups against.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The meter's period: rt-loop's.
const PERIOD_NS: u64 = shm_types::dims::CONTROL_PERIOD_NS;

/// A thread that measures how late a SCHED_FIFO thread wakes up.
pub struct HostStallMeter {
    /// Latest wake-up since the last [`Self::take_worst_ns`], ns.
    worst_ns: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl HostStallMeter {
    /// Starts the meter at SCHED_FIFO `priority`; `Err` (the reason) when the thread cannot
    /// run with it (not root): a normal thread's lateness says nothing about real-time ones.
    pub fn start(priority: i32) -> Result<Self, String> {
        let worst_ns = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (worst_ns, stop) = (worst_ns.clone(), stop.clone());
            std::thread::Builder::new()
                .name("host-stall".into())
                .spawn(move || {
                    let param = libc::sched_param {
                        sched_priority: priority,
                    };
                    // SAFETY: pthread_self() is this live thread; `param` is a valid
                    // sched_param for the call's duration.
                    let rc = unsafe {
                        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param)
                    };
                    let ok = rc == 0;
                    ready_tx
                        .send(if ok {
                            Ok(())
                        } else {
                            Err(format!(
                                "SCHED_FIFO {priority}: {}",
                                std::io::Error::from_raw_os_error(rc)
                            ))
                        })
                        .ok();
                    if ok {
                        measure(&worst_ns, &stop);
                    }
                })
                .map_err(|e| format!("host-stall thread: {e}"))?
        };
        let ready = ready_rx
            .recv()
            .unwrap_or_else(|_| Err("host-stall thread ended".into()));
        let meter = Self {
            worst_ns,
            stop,
            thread: Some(thread),
        };
        ready.map(|()| meter)
    }

    /// The latest wake-up since the previous call, ns (0 before the first period ends).
    pub fn take_worst_ns(&self) -> u64 {
        self.worst_ns.swap(0, Ordering::Relaxed)
    }
}

impl Drop for HostStallMeter {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}

/// The meter's loop: sleep to the next absolute deadline, keep the latest wake-up.
fn measure(worst_ns: &AtomicU64, stop: &AtomicBool) {
    let mut deadline = shm_types::clock::monotonic_now_ns() + PERIOD_NS;
    while !stop.load(Ordering::Relaxed) {
        rt_loop::rt_setup::sleep_until(deadline);
        let now = shm_types::clock::monotonic_now_ns();
        worst_ns.fetch_max(now.saturating_sub(deadline), Ordering::Relaxed);
        deadline += PERIOD_NS;
        if deadline < now {
            // Held off for more than a period: the next deadline from now, not a burst of
            // wake-ups that would each count the same stall again.
            deadline = now + PERIOD_NS;
        }
    }
}

/// The meter's readings over the last few seconds (sans-IO: the caller passes the time).
#[derive(Debug, Default)]
pub struct StallWindow {
    samples: VecDeque<(Instant, u64)>,
}

impl StallWindow {
    /// How long readings are kept.
    const KEEP: Duration = Duration::from_secs(10);

    /// Adds a reading taken at `now` (the meter's latest wake-up since the previous one).
    pub fn push(&mut self, now: Instant, worst_ns: u64) {
        self.samples.push_back((now, worst_ns));
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| now.saturating_duration_since(*t) > Self::KEEP)
        {
            self.samples.pop_front();
        }
    }

    /// The latest wake-up among the readings taken within `span` before `now`, ms.
    pub fn worst_ms_within(&self, now: Instant, span: Duration) -> f64 {
        self.samples
            .iter()
            .filter(|(t, _)| now.saturating_duration_since(*t) <= span)
            .map(|(_, w)| *w)
            .max()
            .unwrap_or(0) as f64
            * 1e-6
    }
}

/// The meter with its window, as the story keeps them: the reason instead when the meter
/// could not run.
pub struct Stalls {
    meter: Result<HostStallMeter, String>,
    window: StallWindow,
}

impl Stalls {
    /// Starts the meter at rt-loop's priority.
    pub fn start() -> Self {
        Self {
            meter: HostStallMeter::start(crate::reference_latency::priority()),
            window: StallWindow::default(),
        }
    }

    /// Why the meter does not run, when it does not.
    pub fn not_running(&self) -> Option<&str> {
        self.meter.as_ref().err().map(String::as_str)
    }

    /// Takes the meter's reading into the window.
    pub fn read(&mut self, now: Instant) {
        if let Ok(m) = &self.meter {
            self.window.push(now, m.take_worst_ns());
        }
    }

    /// The latest wake-up of a SCHED_FIFO thread within `span` before `now`, ms; `None`
    /// without a meter.
    pub fn worst_ms_within(&mut self, now: Instant, span: Duration) -> Option<f64> {
        self.read(now);
        self.meter
            .is_ok()
            .then(|| self.window.worst_ms_within(now, span))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_answers_with_the_latest_wake_up_within_the_span_and_forgets_old_readings() {
        let t0 = Instant::now();
        let mut w = StallWindow::default();
        w.push(t0, 30_000_000);
        w.push(t0 + Duration::from_secs(4), 1_000_000);
        w.push(t0 + Duration::from_secs(5), 2_000_000);
        let now = t0 + Duration::from_secs(5);
        assert_eq!(w.worst_ms_within(now, Duration::from_secs(3)), 2.0);
        assert_eq!(w.worst_ms_within(now, Duration::from_secs(6)), 30.0);
        w.push(t0 + Duration::from_secs(11), 0);
        assert_eq!(w.samples.len(), 3, "the reading of t0 is older than 10 s");
        assert_eq!(
            w.worst_ms_within(t0 + Duration::from_secs(11), Duration::from_secs(60)),
            2.0
        );
    }

    /// Holds every CPU of this process with a SCHED_FIFO 99 busy loop for `hold`: what a
    /// host that takes the machine's CPUs away does to real-time threads below it.
    fn stall_every_cpu(hold: Duration) {
        // SAFETY: a zeroed cpu_set_t is a valid empty set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: fills `set` for this thread (pid 0), writing no more than its size.
        let rc = unsafe { libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) };
        assert_eq!(rc, 0, "sched_getaffinity");
        let cpus: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            // SAFETY: `i` is below CPU_SETSIZE, the set's capacity.
            .filter(|&i| unsafe { libc::CPU_ISSET(i, &set) })
            .collect();
        let start = std::sync::Barrier::new(cpus.len());
        std::thread::scope(|scope| {
            for &cpu in &cpus {
                let start = &start;
                let hog = std::thread::Builder::new().name(format!("stall-cpu{cpu}"));
                hog.spawn_scoped(scope, move || {
                    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET adds `cpu`
                    // (below CPU_SETSIZE); both calls act on this thread and read only the
                    // values passed for the call's duration.
                    unsafe {
                        let mut one: libc::cpu_set_t = std::mem::zeroed();
                        libc::CPU_SET(cpu, &mut one);
                        assert_eq!(
                            libc::sched_setaffinity(0, std::mem::size_of_val(&one), &one),
                            0
                        );
                        let param = libc::sched_param { sched_priority: 99 };
                        assert_eq!(
                            libc::pthread_setschedparam(
                                libc::pthread_self(),
                                libc::SCHED_FIFO,
                                &param
                            ),
                            0
                        );
                    }
                    start.wait();
                    let until = Instant::now() + hold;
                    while Instant::now() < until {
                        std::hint::spin_loop();
                    }
                })
                .unwrap();
            }
        });
    }

    #[test]
    fn the_meter_sees_real_time_threads_held_off_when_every_cpu_is_taken() {
        // SAFETY: geteuid has no preconditions and cannot fail.
        if unsafe { libc::geteuid() } != 0 {
            eprintln!("skipped: SCHED_FIFO needs root (CI runs as root)");
            return;
        }
        let meter = match HostStallMeter::start(crate::reference_latency::priority()) {
            Ok(m) => m,
            Err(why) => {
                eprintln!("skipped: root without SCHED_FIFO here ({why})");
                return;
            }
        };
        std::thread::sleep(Duration::from_millis(50));
        meter.take_worst_ns();
        stall_every_cpu(Duration::from_millis(40));
        std::thread::sleep(Duration::from_millis(30));
        let worst_ms = meter.take_worst_ns() as f64 * 1e-6;
        assert!(
            worst_ms >= 30.0,
            "every CPU held 40 ms by SCHED_FIFO 99, the meter saw {worst_ms:.1} ms"
        );
        assert!(worst_ms > crate::story_file::HOST_STALL_MS);
    }

    #[test]
    fn an_empty_window_saw_no_stall() {
        assert_eq!(
            StallWindow::default().worst_ms_within(Instant::now(), Duration::from_secs(3)),
            0.0
        );
    }
}
