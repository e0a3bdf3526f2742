//! `rt-check`: inspects the machine the FlowCorrect stack runs on and says what to change for
//! rt-loop's 125 Hz SCHED_FIFO loop — a PREEMPT_RT kernel, an isolated and tickless loop CPU,
//! the `performance` governor, SMT off, RLIMIT_RTPRIO and RLIMIT_MEMLOCK, the NIC's IRQs off
//! the loop CPU, RT throttling kept as a safety net, the TSC clock source, bare metal, timer
//! migration — and writes the systemd units that start the stack on the right CPUs.
//!
//! Sans-IO: [`probe::probe`] is the only code that reads the machine; it fills [`Facts`] with
//! the text of each file (or the error of reading it). [`evaluate`] turns `Facts` into
//! [`Finding`]s without touching the system, so tests feed it fixture texts.

pub mod checks;
pub mod cpulist;
pub mod facts;
pub mod finding;
pub mod irqs;
pub mod probe;
pub mod report;
pub mod units;

pub use checks::evaluate;
pub use cpulist::CpuSet;
pub use facts::{Facts, ReadError};
pub use finding::{Finding, Options, Status};
pub use report::Report;
