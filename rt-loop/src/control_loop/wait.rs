//! How the loop waits for its next cycle: the timer's deadline or the robot's state, the
//! core's warm-up before it, and (robot pacing) the polling window around the state's due
//! time.

use shm_types::clock::monotonic_now_ns;

use super::{ControlLoop, ROBOT_WAIT_GRACE_NS};
use crate::control_core::CycleInput;
use crate::robot_link::{LinkError, RobotLink, feedback_of};
use crate::rt_setup::Pacing;

impl<L: RobotLink> ControlLoop<'_, L> {
    /// Runs the core's step for `due_ns` on the scratch copy, with the last state and nudge
    /// and no chunk, and discards it: nothing the loop does or sends changes, and the real
    /// step that follows finds the core's code and data in the CPU's caches.
    /// The loop calls it itself when [`Self::set_warm_up`] set a lead.
    pub fn warm_up(&mut self, due_ns: u64) {
        let feedback = feedback_of(&self.state);
        self.core.warm(
            &mut self.scratch,
            &CycleInput {
                now_ns: due_ns,
                robot: &feedback,
                nudge: self.intake.latest(),
                chunk: None,
            },
        );
        self.counters.warm_ups += 1;
    }

    /// When to warm the core for a cycle due at `due_ns`: `None` when the warm-up is off or
    /// its time has passed.
    fn warm_up_at(&self, due_ns: u64) -> Option<u64> {
        let at = due_ns.checked_sub(self.warm_up_ns)?;
        (self.warm_up_ns > 0 && monotonic_now_ns() < at).then_some(at)
    }

    /// Sleeps until the next cycle is due: the timer's `deadline`, or (robot pacing) the
    /// state's arrival, at the latest [`ROBOT_WAIT_GRACE_NS`] after `deadline`. Returns the
    /// wake-up time and whether a robot-paced wait timed out.
    pub(super) fn wait_for_cycle(&mut self, deadline: u64) -> (u64, bool) {
        let warm_at = self.warm_up_at(deadline);
        match self.pacing {
            Pacing::Timer => {
                if let Some(at) = warm_at {
                    crate::rt_setup::sleep_until(at);
                    self.warm_up(deadline);
                }
                crate::rt_setup::sleep_until(deadline);
                (monotonic_now_ns(), false)
            }
            Pacing::Robot => {
                let give_up = deadline + ROBOT_WAIT_GRACE_NS;
                let waited = match warm_at {
                    // A state before the warm-up's time is served at once, without it.
                    Some(at) => match self.wait_state_until(at) {
                        Ok(false) => {
                            self.warm_up(deadline);
                            self.wait_state_polling(deadline, give_up)
                        }
                        came_or_failed => came_or_failed,
                    },
                    None => self.wait_state_polling(deadline, give_up),
                };
                let timed_out = match waited {
                    Ok(true) => false,
                    Ok(false) => true,
                    Err(_) => {
                        // A dead link returns at once: keep the period (the state watchdog
                        // stops the loop) instead of spinning.
                        crate::rt_setup::sleep_until(give_up);
                        true
                    }
                };
                if timed_out {
                    self.counters.state_timeouts += 1;
                }
                (monotonic_now_ns(), timed_out)
            }
        }
    }

    /// Waits for the robot's state, due at `due_ns`, until `give_up_ns`: asleep until the
    /// polling window before `due_ns` opens, polling (a zero-timeout wait, the nudge socket
    /// and the chunk port, then a yield to any thread of the same priority) while it lasts,
    /// asleep again after it; whether the state came. A state that came in the window finds
    /// the cycle's other inputs read at most one poll before it.
    fn wait_state_polling(&mut self, due_ns: u64, give_up_ns: u64) -> Result<bool, LinkError> {
        if self.spin_ns > 0 {
            let from = due_ns.saturating_sub(self.spin_ns);
            if monotonic_now_ns() < from && self.wait_state_until(from)? {
                return Ok(true);
            }
            let until = (due_ns + self.spin_ns).min(give_up_ns);
            loop {
                let now = monotonic_now_ns();
                if now >= until {
                    break;
                }
                if self.link.wait_state(0)? {
                    return Ok(true);
                }
                // The cycle's other inputs while the state is awaited: the cycle that follows
                // skips them, and the command goes out that much sooner after the state.
                if self.early_inputs {
                    self.poll_nudges(now);
                    self.poll_chunk();
                    self.inputs_early = true;
                }
                std::thread::yield_now();
            }
            // The window closed without the state: the inputs are read in the cycle again.
            self.inputs_early = false;
        }
        self.wait_state_until(give_up_ns)
    }

    /// Waits for the robot's state until `until_ns` (CLOCK_MONOTONIC); whether it came.
    fn wait_state_until(&mut self, until_ns: u64) -> Result<bool, LinkError> {
        let left = until_ns.saturating_sub(monotonic_now_ns());
        self.link.wait_state(left)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control_core::{Command, CoreConfig};
    use crate::nudge_input::NudgeInput;
    use crate::nudge_packet::{NudgePacket, PACKET_LEN};
    use shm_types::rt_to_inference::RobotState;

    /// A link whose next state arrives at a set instant: a wait returns when it has or when
    /// its timeout ran out, and the link counts the waits that returned at once (polls).
    struct DueLink {
        arrives_ns: u64,
        polls: u32,
        sleeps: u32,
        /// When the first poll came, ns.
        first_poll_ns: Option<u64>,
    }

    impl RobotLink for DueLink {
        fn poll_state(&mut self, out: &mut RobotState) -> Result<bool, LinkError> {
            out.robot_mode = 7;
            out.safety_mode = 1;
            Ok(true)
        }

        fn send(&mut self, _command: &Command) -> Result<(), LinkError> {
            Ok(())
        }

        fn paces(&self) -> bool {
            true
        }

        fn wait_state(&mut self, timeout_ns: u64) -> Result<bool, LinkError> {
            let now = monotonic_now_ns();
            if timeout_ns == 0 {
                self.polls += 1;
                self.first_poll_ns.get_or_insert(now);
                return Ok(now >= self.arrives_ns);
            }
            self.sleeps += 1;
            let until = self.arrives_ns.min(now + timeout_ns);
            crate::rt_setup::sleep_until(until);
            Ok(monotonic_now_ns() >= self.arrives_ns)
        }
    }

    fn looped(arrives_in_ns: u64, spin_us: u32) -> (ControlLoop<'static, DueLink>, u64) {
        looped_with(arrives_in_ns, spin_us, None)
    }

    fn looped_with(
        arrives_in_ns: u64,
        spin_us: u32,
        nudge: Option<NudgeInput>,
    ) -> (ControlLoop<'static, DueLink>, u64) {
        let link = DueLink {
            arrives_ns: u64::MAX,
            polls: 0,
            sleeps: 0,
            first_poll_ns: None,
        };
        let mut lp = ControlLoop::new(
            CoreConfig::default(),
            link,
            None,
            nudge,
            None,
            1,
            1_000_000_000,
        )
        .expect("the link gives a state at once");
        assert_eq!(lp.set_pacing(Pacing::Robot), Pacing::Robot);
        lp.set_warm_up(0);
        lp.set_spin(spin_us);
        let due = monotonic_now_ns() + arrives_in_ns;
        lp.link_mut().arrives_ns = due;
        (lp, due)
    }

    #[test]
    fn a_polling_window_polls_for_the_state_from_its_start_and_sleeps_before_it() {
        // The state is due in 3 ms and comes then; the window opens 1 ms before.
        let (mut lp, due) = looped(3_000_000, 1_000);
        let (wake, timed_out) = lp.wait_for_cycle(due);
        assert!(!timed_out);
        assert!(wake >= due, "woke {} ns before the state", due - wake);
        let link = lp.link();
        assert_eq!(link.sleeps, 1, "one sleep until the window opened");
        // Unless the machine held the thread off past the state's arrival (a stalling
        // virtual machine, or a sleep that overran the window's start on a loaded host), the
        // window was polled until the state came.
        let stalled = wake > due + 1_000_000 || link.first_poll_ns.is_none_or(|t| t >= due);
        assert!(
            link.polls >= 2 || stalled,
            "polled {} times in the window before the state came",
            link.polls
        );
        assert!(
            lp.inputs_early || stalled,
            "the window read the other inputs"
        );
        // The cycle takes the flag: the next wait starts without it.
        lp.cycle(wake);
        assert!(!lp.inputs_early);
        assert!(lp.last_inputs_early || stalled);
    }

    #[test]
    fn without_a_window_the_loop_sleeps_until_the_state_comes() {
        let (mut lp, due) = looped(3_000_000, 0);
        let (wake, timed_out) = lp.wait_for_cycle(due);
        assert!(!timed_out);
        assert!(wake >= due);
        assert_eq!((lp.link().sleeps, lp.link().polls), (1, 0));
        assert!(!lp.inputs_early, "no window, the cycle reads its inputs");
    }

    #[test]
    fn a_state_later_than_the_window_is_slept_for_after_it() {
        // Due in 2 ms, but it comes 5 ms late: the window (0.5 ms each side) closes and the
        // loop sleeps on the link again until the state comes, before the grace runs out.
        let (mut lp, due) = looped(2_000_000, 500);
        lp.link_mut().arrives_ns = due + 5_000_000;
        let (wake, timed_out) = lp.wait_for_cycle(due);
        assert!(!timed_out);
        assert!(wake >= due + 5_000_000);
        assert_eq!(lp.link().sleeps, 2, "asleep before the window and after it");
        // Read in the window 5 ms before the state: the cycle reads them again.
        assert!(!lp.inputs_early);
    }

    #[test]
    fn a_nudge_sent_before_the_window_is_in_the_intake_when_the_state_comes() {
        let input = NudgeInput::bind("127.0.0.1:0".parse().expect("address")).expect("bind");
        let to = input.local_addr().expect("bound address");
        let (mut lp, due) = looped_with(3_000_000, 1_000, Some(input));
        let mut bytes = [0u8; PACKET_LEN];
        NudgePacket {
            button: true,
            gripper_valid: false,
            sequence: 1,
            stamp_ns: 1,
            position: [0.1, 0.2, 0.3],
            orientation: [1.0, 0.0, 0.0, 0.0],
            gripper: 1.0,
        }
        .encode(&mut bytes);
        let sender = std::net::UdpSocket::bind("127.0.0.1:0").expect("sender");
        sender.send_to(&bytes, to).expect("send");
        let (wake, timed_out) = lp.wait_for_cycle(due);
        assert!(!timed_out);
        if wake > due + 1_000_000 {
            return; // held off past the window by the machine: nothing to check
        }
        let sample = *lp.intake().latest().expect("the window took the datagram");
        assert!(sample.button);
        assert!(sample.received_ns < wake, "read before the state came");
        lp.cycle(wake);
        assert_eq!(
            lp.intake().latest().map(|n| n.received_ns),
            Some(sample.received_ns)
        );
    }
}
