//! The systemd units that start the stack: rt-loop with its real-time limits and CPU,
//! inference off the loop CPU, and a target that groups them. `deploy/systemd/` in the
//! repository holds them as written for a 4-CPU machine ([`UnitOptions::reference`]).

use crate::cpulist::CpuSet;

/// What the units are written for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnitOptions {
    /// The machine's online CPUs.
    pub cpus: CpuSet,
    /// The loop's CPU (rt-loop `--cpu`), one of `cpus`.
    pub loop_cpu: u32,
    /// rt-loop's SCHED_FIFO priority (`--priority`), 1–99.
    pub priority: u32,
}

/// One unit file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnitFile {
    /// File name (`flowcorrect-rt-loop.service`).
    pub name: &'static str,
    /// Its text.
    pub text: String,
}

impl UnitOptions {
    /// The units committed under `deploy/systemd/`: CPUs 0-3, the loop on CPU 3 at priority 80.
    pub fn reference() -> Self {
        Self {
            cpus: CpuSet::from_cpus(0..=3),
            loop_cpu: 3,
            priority: 80,
        }
    }
}

/// The units for `opts`: `flowcorrect-rt-loop.service`, `flowcorrect-inference.service` and
/// `flowcorrect.target`. Refused when the loop CPU is not among the CPUs, when no CPU is left
/// for the rest of the stack, or when the priority is outside 1–99.
pub fn generate(opts: &UnitOptions) -> Result<Vec<UnitFile>, String> {
    if !opts.cpus.contains(opts.loop_cpu) {
        return Err(format!(
            "loop CPU {} is not among the CPUs {}",
            opts.loop_cpu, opts.cpus
        ));
    }
    let others = opts.cpus.without(opts.loop_cpu);
    if others.is_empty() {
        return Err(format!(
            "CPUs {}: no CPU is left for inference and rt-loop's other threads once CPU {} is the loop's",
            opts.cpus, opts.loop_cpu
        ));
    }
    if !(1..=99).contains(&opts.priority) {
        return Err(format!(
            "priority {} is outside SCHED_FIFO's 1-99",
            opts.priority
        ));
    }
    let header = header(opts, &others);
    Ok(vec![
        UnitFile {
            name: "flowcorrect-rt-loop.service",
            text: format!("{header}{}", rt_loop(opts, &others)),
        },
        UnitFile {
            name: "flowcorrect-inference.service",
            text: format!("{header}{}", inference(&others)),
        },
        UnitFile {
            name: "flowcorrect.target",
            text: format!("{header}{}", target(&others)),
        },
    ])
}

fn header(opts: &UnitOptions, others: &CpuSet) -> String {
    let r = UnitOptions::reference();
    format!(
        "# Written by `rt-check --units` (tools/rt-check) for CPUs {cpus}: the loop on CPU {cpu} at
# SCHED_FIFO priority {prio}, the rest of the stack on CPUs {others}. For another machine:
#   rt-check --units /etc/systemd/system --cpu <loop CPU>   (then systemctl daemon-reload)
# The copies in deploy/systemd/ are written with --cpus {rcpus} --cpu {rcpu} --priority {rprio}.
",
        cpus = opts.cpus,
        cpu = opts.loop_cpu,
        prio = opts.priority,
        rcpus = r.cpus,
        rcpu = r.loop_cpu,
        rprio = r.priority,
    )
}

fn rt_loop(opts: &UnitOptions, others: &CpuSet) -> String {
    let cpu = opts.loop_cpu;
    let prio = opts.priority;
    format!(
        "
[Unit]
Description=FlowCorrect rt-loop: the 125 Hz UR10 control loop (SCHED_FIFO {prio}, CPU {cpu})
# Started and stopped with the stack: systemctl start flowcorrect.target
PartOf=flowcorrect.target
# The controller is reached over the network: wait until it is configured.
Wants=network-online.target
After=network-online.target
# After inference, whose first chunk the loop waits for ([schedule] first_chunk_timeout_s).
After=flowcorrect-inference.service

[Service]
Type=simple
# A user of its own (useradd --system --no-create-home flowcorrect); inference runs as the same
# user so both open the same iceoryx2 services. The limits below give it SCHED_FIFO and
# mlockall without root.
User=flowcorrect
Group=flowcorrect
# /var/lib/flowcorrect, owned by that user: a place for [recorder] directory.
StateDirectory=flowcorrect
# The configuration: install -D rt-loop/rt-loop.toml /etc/flowcorrect/rt-loop.toml
# rt-loop switches its loop thread to SCHED_FIFO {prio} and pins it to CPU {cpu} itself
# ([rt] in the configuration; the flags here override it). No CPUSchedulingPolicy= on
# purpose: it would make rt-loop's other threads (iceoryx2 publisher, recorder) real-time
# too, at the loop's priority.
ExecStart=/usr/local/bin/rt-loop --config /etc/flowcorrect/rt-loop.toml --cpu {cpu} --priority {prio}
# Where everything but the loop thread runs: off the loop CPU (the loop thread moves itself
# to CPU {cpu}; an affinity set here does not stop it).
CPUAffinity={others}
# SCHED_FIFO priorities up to 99 without CAP_SYS_NICE (rt-loop asks for {prio}).
LimitRTPRIO=99
# mlockall(MCL_CURRENT | MCL_FUTURE) of all of rt-loop's memory without CAP_IPC_LOCK.
LimitMEMLOCK=infinity
# SIGTERM asks for a safe stop: the servo stops, the recording is flushed, exit 0.
KillSignal=SIGTERM
TimeoutStopSec=10
# A real-time loop that died must not start the robot again on its own: a person looks at
# the log first (journalctl -u flowcorrect-rt-loop) and restarts the stack.
Restart=no
"
    )
}

fn inference(others: &CpuSet) -> String {
    format!(
        "
[Unit]
Description=FlowCorrect inference: the policy in ONNX Runtime, serving action chunks
# Started and stopped with the stack: systemctl start flowcorrect.target
PartOf=flowcorrect.target

[Service]
Type=simple
# The same user as rt-loop (the iceoryx2 services are shared between them).
User=flowcorrect
Group=flowcorrect
# /var/lib/flowcorrect: the policy package and the adapter folder below live there.
StateDirectory=flowcorrect
# The ONNX Runtime library (1.31 or later) inference loads at start.
Environment=ORT_DYLIB_PATH=/usr/local/lib/libonnxruntime.so
# The policy package, and adapters only from the adapter folder. Add
# --adapter-public-key FILE to load only adapters the trainer signed, and
# --guard-distance-m D for the run-time guard on adapted chunks.
ExecStart=/usr/local/bin/inference --policy /var/lib/flowcorrect/policy --adapter-dir /var/lib/flowcorrect/adapters
# Normal scheduling, ahead of ordinary tasks and of the trainer (nice 10): when chunks come
# late, rt-loop holds the arm and then stops it.
Nice=-5
# Off the loop CPU.
CPUAffinity={others}
# No restart on its own either: rt-loop stops the arm when chunks stop coming; a person
# restarts the stack (systemctl restart flowcorrect.target).
Restart=no
"
    )
}

fn target(others: &CpuSet) -> String {
    format!(
        "
[Unit]
Description=FlowCorrect stack: rt-loop and inference
Wants=flowcorrect-inference.service flowcorrect-rt-loop.service
# No [Install] section on purpose: the stack moves the robot, so it is started by a person
# (systemctl start flowcorrect.target), never at boot.
# The trainer is run by hand for each correction session, off the loop CPU and below
# inference:  taskset -c {others} nice -n 10 trainer correct ...
"
    )
}
