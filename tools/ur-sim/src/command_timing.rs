//! What each controller cycle got from its RTDE client, sans-IO: the age of the command the
//! cycle used, and the cycles that saw no new command or more than one.
//!
//! A controller cycle uses the newest command that arrived since the cycle before. Its
//! **age** is how old the freshest state the client could have computed it from was when it
//! arrived: the time from the controller's last state package (sent before the command
//! arrived) to the command's arrival. A client that answers each state package at once sends
//! commands a few hundred microseconds old; one on its own timer sends commands 0–8 ms old,
//! depending on where its phase lies against the controller's.
//!
//! A cycle that saw **no new command** reuses the previous one (the arm gets the same target
//! twice); one that saw **two or more** used the newest and **skipped** the others (a target
//! the arm never got). Cycles with no new command are counted only between two commands, so
//! the end of a session (the client stopped sending) is not counted as missing.

use crate::sim::CYCLE_NS;
use rt_loop::latency_stats::RunHistogram;

/// The figures of one or more sessions.
#[derive(Clone, Debug, Default)]
pub struct CommandTimingStats {
    /// Cycles that used a new command.
    pub cycles: u64,
    /// Cycles between two commands that saw no new command.
    pub missing: u64,
    /// Commands that arrived but no cycle used (a newer one arrived before the cycle).
    pub skipped: u64,
    /// Age of every used command (5 µs buckets).
    pub age: RunHistogram,
    /// Largest age, ns.
    pub max_age_ns: u64,
    /// Controller cycles that ran more than half a period after they were due: the
    /// controller's own thread was held up (on a shared host, the host stalled it), so the
    /// cycle before or after it may see no new command or two through no fault of the
    /// client. A real controller's cycle is not late.
    pub late_cycles: u64,
}

impl CommandTimingStats {
    /// Adds `other`'s figures to these.
    pub fn merge(&mut self, other: &Self) {
        self.cycles += other.cycles;
        self.missing += other.missing;
        self.skipped += other.skipped;
        self.age.merge(&other.age);
        self.max_age_ns = self.max_age_ns.max(other.max_age_ns);
        self.late_cycles += other.late_cycles;
    }

    /// One line for a log: cycles, age p50/p99/max, missing and skipped, late controller
    /// cycles.
    pub fn line(&self) -> String {
        format!(
            "{} cycles used a new command: age p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {} cycles without a new command, {} commands skipped; {} controller cycles ran late",
            self.cycles,
            self.age.quantile_ns(0.5) as f64 / 1e3,
            self.age.quantile_ns(0.99) as f64 / 1e3,
            self.max_age_ns as f64 / 1e3,
            self.missing,
            self.skipped,
            self.late_cycles
        )
    }
}

/// One client connection's command timing.
#[derive(Clone, Debug, Default)]
pub struct CommandTiming {
    last_state_ns: Option<u64>,
    /// Age of the newest command since the last cycle, and how many arrived.
    newest_age_ns: u64,
    since_cycle: u64,
    /// Cycles without a command since the last command (counted once the next one comes).
    pending_missing: u64,
    seen_command: bool,
    stats: CommandTimingStats,
}

impl CommandTiming {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The controller sent a state package to the client at `now_ns`.
    pub fn on_state_sent(&mut self, now_ns: u64) {
        self.last_state_ns = Some(now_ns);
    }

    /// A command (an RTDE input data package) arrived at `now_ns`.
    pub fn on_command(&mut self, now_ns: u64) {
        // A command before the first state package answers nothing: age from its arrival.
        self.newest_age_ns = now_ns.saturating_sub(self.last_state_ns.unwrap_or(now_ns));
        self.since_cycle += 1;
        if self.seen_command {
            self.stats.missing += std::mem::take(&mut self.pending_missing);
        }
        self.seen_command = true;
    }

    /// Commands that arrived since the last controller cycle: what the next cycle takes.
    pub fn commands_since_cycle(&self) -> u64 {
        self.since_cycle
    }

    /// A controller cycle ran and took the inputs, `late_ns` after it was due.
    pub fn on_cycle(&mut self, late_ns: u64) {
        if late_ns > CYCLE_NS / 2 {
            self.stats.late_cycles += 1;
        }
        match self.since_cycle {
            0 => {
                if self.seen_command {
                    self.pending_missing += 1;
                }
            }
            n => {
                self.stats.cycles += 1;
                self.stats.skipped += n - 1;
                self.stats.age.push(self.newest_age_ns);
                self.stats.max_age_ns = self.stats.max_age_ns.max(self.newest_age_ns);
            }
        }
        self.since_cycle = 0;
    }

    /// Starts the figures afresh (a measurement begins), keeping what the next cycle needs.
    pub fn reset_stats(&mut self) {
        self.stats = CommandTimingStats::default();
        self.pending_missing = 0;
    }

    /// The figures so far.
    pub fn stats(&self) -> &CommandTimingStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 8_000_000;

    #[test]
    fn a_client_answering_each_state_has_its_reaction_time_as_age_and_no_gaps() {
        let mut t = CommandTiming::new();
        for k in 0..100u64 {
            t.on_cycle(0);
            t.on_state_sent(k * P);
            t.on_command(k * P + 150_000);
        }
        t.on_cycle(0);
        let s = t.stats();
        assert_eq!((s.cycles, s.missing, s.skipped), (100, 0, 0));
        assert_eq!(s.max_age_ns, 150_000);
        assert_eq!(s.age.quantile_ns(0.99), 155_000);
    }

    #[test]
    fn a_client_on_a_drifting_timer_leaves_cycles_empty_and_doubles_others() {
        let mut t = CommandTiming::new();
        // The client's period is 1 % longer than the controller's: over 300 cycles its phase
        // crosses the controller's three times.
        let client = |i: u64| i * (P + P / 100) + 3_000_000;
        let mut i = 0;
        for k in 1..=300u64 {
            while client(i) < k * P {
                t.on_command(client(i));
                i += 1;
            }
            t.on_cycle(0);
            t.on_state_sent(k * P);
        }
        let s = t.stats();
        assert!(s.missing >= 2, "{}", s.line());
        // Every cycle used a command or had none (the last ones may still be pending).
        assert!(
            (298..=300).contains(&(s.cycles + s.missing)),
            "{}",
            s.line()
        );
        assert_eq!(s.skipped, 0, "a slower client never doubles up");
        assert!(
            s.max_age_ns > 7_000_000,
            "its phase sweeps the whole period"
        );
    }

    #[test]
    fn the_end_of_a_session_is_not_counted_as_missing() {
        let mut t = CommandTiming::new();
        t.on_command(1);
        t.on_cycle(0);
        for _ in 0..50 {
            t.on_cycle(0);
        }
        assert_eq!(t.stats().missing, 0);
        t.on_command(2);
        t.on_command(3);
        t.on_cycle(0);
        assert_eq!(t.stats().missing, 50, "a gap between commands is");
        assert_eq!(t.stats().skipped, 1);
    }

    #[test]
    fn a_cycle_run_more_than_half_a_period_late_is_counted_as_the_controller_s() {
        let mut t = CommandTiming::new();
        t.on_cycle(0);
        t.on_state_sent(0);
        t.on_command(100_000);
        t.on_cycle(P / 2); // exactly half: on time
        t.on_state_sent(P);
        t.on_command(P + 100_000);
        t.on_cycle(P / 2 + 1); // held up
        t.on_cycle(0); // the catch-up cycle right after it: no new command
        t.on_state_sent(2 * P);
        t.on_command(2 * P + 100_000);
        t.on_cycle(0);
        let s = t.stats();
        assert_eq!(s.late_cycles, 1, "{}", s.line());
        assert_eq!((s.cycles, s.missing, s.skipped), (3, 1, 0), "{}", s.line());
        assert!(
            s.line().ends_with("1 controller cycles ran late"),
            "{}",
            s.line()
        );
    }
}
