//! The clock the sans-IO cores take: real (CLOCK_MONOTONIC) or simulated.
//!
//! Cores never read time themselves; their callers pass `now_ns` from a [`Clock`], so the same
//! code runs at 125 Hz on a robot and many times faster than real time in evaluation.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of monotonic time in nanoseconds.
pub trait Clock: Send + Sync {
    /// Current time, ns.
    fn now_ns(&self) -> u64;
}

/// CLOCK_MONOTONIC, the clock every process stamps payloads with.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }
}

/// CLOCK_MONOTONIC now, ns. One `clock_gettime` (vDSO: no system call on Linux).
pub fn monotonic_now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time the calling thread has used, ns (CLOCK_THREAD_CPUTIME_ID).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; both clocks used here always exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A simulated clock: time moves only when told. Clones share the same time.
#[derive(Clone, Debug, Default)]
pub struct SimClock {
    now: Arc<AtomicU64>,
}

impl SimClock {
    /// A simulated clock starting at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Moves time forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        self.now.fetch_add(dt_ns, Ordering::AcqRel);
    }

    /// Sets the time; a value earlier than now is ignored (time never runs backwards).
    pub fn set(&self, t_ns: u64) {
        self.now.fetch_max(t_ns, Ordering::AcqRel);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back() {
        let c = MonotonicClock;
        let a = c.now_ns();
        let b = c.now_ns();
        assert!(b >= a && a > 0);
    }

    #[test]
    fn sim_clock_moves_only_forward_and_is_shared() {
        let c = SimClock::new(10);
        let d = c.clone();
        c.advance(5);
        assert_eq!(d.now_ns(), 15);
        d.set(3);
        assert_eq!(c.now_ns(), 15);
        d.set(100);
        assert_eq!(c.now_ns(), 100);
    }
}
