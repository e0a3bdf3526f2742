//! The outcome of one check and the options the checks are judged against.

use serde::Serialize;

/// How a check came out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As the stack needs it.
    Ok,
    /// Works, but costs latency or safety margin; the advice says what to change.
    Warn,
    /// rt-loop will not get what it asks for (its SCHED_FIFO priority, locked memory, its
    /// CPU).
    Fail,
    /// Could not be told (a file unreadable or absent); the text says which.
    Unknown,
}

impl Status {
    /// The label in the text report.
    pub fn label(self) -> &'static str {
        match self {
            Status::Ok => "OK",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
            Status::Unknown => "UNKNOWN",
        }
    }
}

/// One check's result.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Finding {
    /// The check's name (`kernel`, `isolation`, `governor`, …).
    pub check: &'static str,
    /// How it came out.
    pub status: Status,
    /// What was found, with the file or value it was read from.
    pub found: String,
    /// What to change: a command, a boot parameter or a configuration line; `None` when
    /// nothing needs changing.
    pub advice: Option<String>,
}

impl Finding {
    /// A finding with `status`.
    pub fn new(
        check: &'static str,
        status: Status,
        found: impl Into<String>,
        advice: Option<String>,
    ) -> Self {
        Self {
            check,
            status,
            found: found.into(),
            advice,
        }
    }

    /// An [`Status::Ok`] finding that needs no change.
    pub fn ok(check: &'static str, found: impl Into<String>) -> Self {
        Self::new(check, Status::Ok, found, None)
    }

    /// A [`Status::Warn`] finding with what to change.
    pub fn warn(check: &'static str, found: impl Into<String>, advice: impl Into<String>) -> Self {
        Self::new(check, Status::Warn, found, Some(advice.into()))
    }

    /// A [`Status::Fail`] finding with what to change.
    pub fn fail(check: &'static str, found: impl Into<String>, advice: impl Into<String>) -> Self {
        Self::new(check, Status::Fail, found, Some(advice.into()))
    }

    /// A [`Status::Unknown`] finding: `found` says what could not be read.
    pub fn unknown(check: &'static str, found: impl Into<String>) -> Self {
        Self::new(check, Status::Unknown, found, None)
    }

    /// A [`Status::Unknown`] finding with what to look at instead.
    pub fn unknown_with(
        check: &'static str,
        found: impl Into<String>,
        advice: impl Into<String>,
    ) -> Self {
        Self::new(check, Status::Unknown, found, Some(advice.into()))
    }
}

/// What the machine is checked for: rt-loop's CPU and priority, the memory it locks and the
/// NIC that reaches the robot.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Options {
    /// The CPU the loop thread runs on (rt-loop's `[rt] cpu` / `--cpu`); `None` takes the
    /// last online CPU.
    pub cpu: Option<u32>,
    /// rt-loop's SCHED_FIFO priority (`[rt] priority` / `--priority`), 1–99.
    pub priority: u32,
    /// The least RLIMIT_MEMLOCK, in MiB, accepted for rt-loop's `mlockall` when the limit is
    /// not unlimited.
    pub memlock_mib: u64,
    /// Only this interface's IRQs (the one that reaches the robot); `None` checks every
    /// interface with a device.
    pub nic: Option<String>,
}

impl Default for Options {
    /// rt-loop's defaults: priority 80, the last CPU, 1 GiB of lockable memory at least,
    /// every NIC.
    fn default() -> Self {
        Self {
            cpu: None,
            priority: 80,
            memlock_mib: 1024,
            nic: None,
        }
    }
}
