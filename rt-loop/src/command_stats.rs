//! How the commands of a run followed the corrected target: cycles commanded, cycles the
//! safety envelope had to cut, the largest distance between command and target — over the
//! whole run and since the last recorded step (which carries it, [`StepControl`]).

use shm_types::Pose;
use shm_types::episode::StepControl;

/// Counts of the commanding cycles; fixed size, updated once a cycle without allocating.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CommandStats {
    /// Cycles that commanded the robot (servo).
    pub servo_cycles: u64,
    /// Cycles in which the envelope clamped the command or the offset, or the corrected
    /// target lay outside the workspace box (the generator stopped the command at its wall).
    pub clamped_cycles: u64,
    /// Largest distance between the commanded position and the corrected target, m.
    pub max_deviation_m: f64,
    /// The same since the last recorded step.
    interval: StepControl,
}

impl CommandStats {
    /// Counts one commanding cycle: the command sent, the corrected target it follows, and
    /// whether the envelope had to cut. A distance that is not finite counts as `f64::MAX`.
    pub fn count(&mut self, command: &Pose, target: &Pose, clamped: bool) {
        let d = (command.position - target.position).norm();
        let d = if d.is_finite() { d } else { f64::MAX };
        self.servo_cycles += 1;
        self.clamped_cycles += u64::from(clamped);
        self.max_deviation_m = self.max_deviation_m.max(d);
        let i = &mut self.interval;
        i.cycles = i.cycles.saturating_add(1);
        i.clamped_cycles = i.clamped_cycles.saturating_add(u32::from(clamped));
        i.max_deviation_m = i.max_deviation_m.max(d);
    }

    /// The cycles since the last call (for the step being recorded), and a fresh interval.
    pub fn take_interval(&mut self) -> StepControl {
        std::mem::take(&mut self.interval)
    }

    /// Adds another run's counts (several rollouts summed; the largest distance kept).
    pub fn absorb(&mut self, other: &CommandStats) {
        self.servo_cycles += other.servo_cycles;
        self.clamped_cycles += other.clamped_cycles;
        self.max_deviation_m = self.max_deviation_m.max(other.max_deviation_m);
    }

    /// Adds the cycles one recorded step carries (a recording's figures read back).
    pub fn absorb_step(&mut self, s: &StepControl) {
        self.servo_cycles += u64::from(s.cycles);
        self.clamped_cycles += u64::from(s.clamped_cycles);
        self.max_deviation_m = self.max_deviation_m.max(s.max_deviation_m);
    }

    /// Share of the commanding cycles the envelope clamped, 0 … 1 (0 before any).
    pub fn clamped_share(&self) -> f64 {
        if self.servo_cycles == 0 {
            0.0
        } else {
            self.clamped_cycles as f64 / self.servo_cycles as f64
        }
    }
}
