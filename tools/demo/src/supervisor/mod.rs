//! Process supervision for the demo: every part of the stack runs as a child in its own
//! process group (so a terminal's Ctrl-C reaches only the demo, which then stops the children
//! in order), with stdout and stderr going to one log file per child.
//!
//! Stopping is ordered by the caller (rt-loop first: it stops the robot), each child gets
//! SIGINT, a grace period to flush its recordings, then SIGKILL for its whole group. If the
//! demo itself dies, the kernel sends every child SIGTERM (`PR_SET_PDEATHSIG`), so no process
//! is left behind.

use std::fs::File;
use std::io::Read;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// What to start.
#[derive(Clone, Debug)]
pub struct ProcessSpec {
    /// Short name (for messages and the log file name).
    pub name: String,
    /// Program to run.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Extra environment variables.
    pub env: Vec<(String, String)>,
    /// Reads the terminal (keyboard tool): keeps stdin and stays in the demo's process group,
    /// so the terminal lets it read; it is then signalled alone, not as a group.
    pub interactive: bool,
    /// SCHED_FIFO priority to start it with (the simulator stands in for a real-time
    /// controller); ignored where the demo may not raise priorities.
    pub realtime_priority: Option<i32>,
    /// Nice value to start it with (training beside the robot: a smaller CPU share than
    /// inference and the scene, but one it can finish on; the real-time processes run under
    /// SCHED_FIFO above every nice level). SCHED_IDLE was tried and starved the trainer while
    /// the simulated camera kept both cores busy.
    pub nice: Option<i32>,
}

impl ProcessSpec {
    /// A spec for `program` with `args`.
    pub fn new(name: &str, program: impl Into<PathBuf>, args: &[&str]) -> Self {
        Self {
            name: name.to_owned(),
            program: program.into(),
            args: args.iter().map(|a| (*a).to_owned()).collect(),
            env: Vec::new(),
            interactive: false,
            realtime_priority: None,
            nice: None,
        }
    }

    /// The command line as one string (for messages).
    pub fn command_line(&self) -> String {
        let mut s = self.program.display().to_string();
        for a in &self.args {
            s.push(' ');
            s.push_str(a);
        }
        s
    }
}

/// A child that ended, and how.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Exited {
    /// Its name.
    pub name: String,
    /// Exit code, when it exited by itself.
    pub code: Option<i32>,
    /// Signal that ended it, when one did.
    pub signal: Option<i32>,
    /// Whether the supervisor had to kill it (it did not stop within the grace period).
    pub killed: bool,
}

impl Exited {
    fn of(name: &str, status: ExitStatus, killed: bool) -> Self {
        Self {
            name: name.to_owned(),
            code: status.code(),
            signal: status.signal(),
            killed,
        }
    }

    /// Whether it stopped cleanly (exit code 0, not killed).
    pub fn clean(&self) -> bool {
        self.code == Some(0) && !self.killed
    }

    /// One line for a summary.
    pub fn describe(&self) -> String {
        match (self.code, self.signal, self.killed) {
            (_, _, true) => format!("{}: killed after the grace period", self.name),
            (Some(c), _, _) => format!("{}: exit code {c}", self.name),
            (None, Some(s), _) => format!("{}: ended by signal {s}", self.name),
            _ => format!("{}: ended", self.name),
        }
    }
}

struct Running {
    name: String,
    child: Child,
    own_group: bool,
}

impl Running {
    /// Kills what the (ended) child left in its process group. The group id cannot have been
    /// reused while any member lives; an interactive child has no group of its own.
    fn kill_leftovers(&self) {
        if self.own_group {
            signal_group(self.child.id(), libc::SIGKILL);
        }
    }

    fn signal(&self, signal: i32) {
        if self.own_group {
            signal_group(self.child.id(), signal);
        } else {
            // SAFETY: kill(2) has no memory-safety preconditions.
            unsafe {
                libc::kill(self.child.id() as i32, signal);
            }
        }
    }
}

/// Handle of a started child.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChildId(usize);

/// The children of one demo run.
pub struct Supervisor {
    log_dir: PathBuf,
    children: Vec<Option<Running>>,
    exited: Vec<Option<Exited>>,
    /// Name and log file of every child started, by id (kept after it ends).
    started: Vec<(String, PathBuf)>,
}

/// Sends `signal` to the process group `pgid`.
fn signal_group(pgid: u32, signal: i32) {
    // SAFETY: kill(2) has no memory-safety preconditions; a negative pid names the group.
    unsafe {
        libc::kill(-(pgid as i32), signal);
    }
}

impl Supervisor {
    /// A supervisor writing child logs into `log_dir` (created).
    pub fn new(log_dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(log_dir)?;
        Ok(Self {
            log_dir: log_dir.to_path_buf(),
            children: Vec::new(),
            exited: Vec::new(),
            started: Vec::new(),
        })
    }

    /// Starts `spec` in its own process group, stdout and stderr into `<log_dir>/<name>.log`.
    pub fn spawn(&mut self, spec: &ProcessSpec) -> anyhow::Result<ChildId> {
        let log = self.log_dir.join(format!("{}.log", spec.name));
        let out = File::create(&log)
            .map_err(|e| anyhow::anyhow!("{}: creating {}: {e}", spec.name, log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err));
        if spec.interactive {
            cmd.stdin(Stdio::inherit());
        } else {
            cmd.stdin(Stdio::null()).process_group(0);
        }
        for (k, v) in &spec.env {
            cmd.env(k, v);
        }
        let priority = spec.realtime_priority;
        let nice = spec.nice;
        // SAFETY: the closure runs in the forked child before exec and calls only prctl(2),
        // signal(2), sched_setscheduler(2) and setpriority(2), which are async-signal-safe;
        // it reads copied scalars and touches no other memory of the parent.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The stop is a SIGINT the child handles. A demo started in the background of
                // a script (`cmd &`) inherits SIGINT ignored, and a shell child cannot trap a
                // signal ignored on entry: it would be killed after the grace period instead
                // of stopping cleanly. The child starts with the default disposition.
                libc::signal(libc::SIGINT, libc::SIG_DFL);
                libc::signal(libc::SIGTERM, libc::SIG_DFL);
                if let Some(p) = priority {
                    let param = libc::sched_param { sched_priority: p };
                    // Best effort: without the privilege the child runs at normal priority.
                    libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                }
                if let Some(n) = nice {
                    // Best effort as well: raising one's own nice value needs no privilege.
                    libc::setpriority(libc::PRIO_PROCESS, 0, n);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| {
            anyhow::anyhow!(
                "{}: cannot start {}: {e}",
                spec.name,
                spec.program.display()
            )
        })?;
        self.started.push((spec.name.clone(), log.clone()));
        self.children.push(Some(Running {
            name: spec.name.clone(),
            child,
            own_group: !spec.interactive,
        }));
        self.exited.push(None);
        Ok(ChildId(self.children.len() - 1))
    }

    /// The log file of a child.
    pub fn log_path(&self, id: ChildId) -> Option<&Path> {
        self.started.get(id.0).map(|(_, p)| p.as_path())
    }

    /// The name of a child.
    pub fn name(&self, id: ChildId) -> String {
        self.started
            .get(id.0)
            .map(|(n, _)| n.clone())
            .unwrap_or_default()
    }

    /// The text of a child's log so far (lossy UTF-8).
    pub fn log_text(&self, id: ChildId) -> String {
        let mut s = Vec::new();
        if let Some(p) = self.log_path(id)
            && let Ok(mut f) = File::open(p)
        {
            let _ = f.read_to_end(&mut s);
        }
        String::from_utf8_lossy(&s).into_owned()
    }

    /// Whether the child is still running (reaps it when it has ended).
    pub fn alive(&mut self, id: ChildId) -> bool {
        let Some(slot) = self.children.get_mut(id.0) else {
            return false;
        };
        let Some(r) = slot.as_mut() else {
            return false;
        };
        match r.child.try_wait() {
            Ok(None) => true,
            Ok(Some(status)) => {
                r.kill_leftovers();
                self.exited[id.0] = Some(Exited::of(&r.name, status, false));
                *slot = None;
                false
            }
            Err(_) => false,
        }
    }

    /// How the child ended, once it has.
    pub fn exit_of(&self, id: ChildId) -> Option<&Exited> {
        self.exited.get(id.0).and_then(|e| e.as_ref())
    }

    /// Children that ended by themselves (not through [`Supervisor::stop`]) and are newly
    /// noticed by this call.
    pub fn reap(&mut self) -> Vec<Exited> {
        let mut v = Vec::new();
        for i in 0..self.children.len() {
            if self.children[i].is_some() && !self.alive(ChildId(i)) {
                v.extend(self.exit_of(ChildId(i)).cloned());
            }
        }
        v
    }

    /// Waits until the child's log contains `needle`, the child ends, `timeout` passes or
    /// `cancel` returns true. Returns whether the text appeared.
    pub fn wait_for_log(
        &mut self,
        id: ChildId,
        needle: &str,
        timeout: Duration,
        cancel: &dyn Fn() -> bool,
    ) -> bool {
        let end = Instant::now() + timeout;
        loop {
            if self.log_text(id).contains(needle) {
                return true;
            }
            if !self.alive(id) || Instant::now() >= end || cancel() {
                return self.log_text(id).contains(needle);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the child to end by itself, at most `timeout`; `None` while it still runs.
    pub fn wait(&mut self, id: ChildId, timeout: Duration) -> Option<Exited> {
        let end = Instant::now() + timeout;
        while self.alive(id) {
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.exit_of(id).cloned()
    }

    /// Sends `signal` to a running child (its process group): fault drills send SIGKILL,
    /// SIGSTOP and SIGCONT this way. False when the child has already ended.
    pub fn signal(&mut self, id: ChildId, signal: i32) -> bool {
        if !self.alive(id) {
            return false;
        }
        match self.children.get(id.0) {
            Some(Some(r)) => {
                r.signal(signal);
                true
            }
            _ => false,
        }
    }

    /// Stops one child: SIGINT to its group, up to `grace` to exit, then SIGKILL to the group.
    /// Returns how it ended (`None` if it had already been reaped).
    pub fn stop(&mut self, id: ChildId, grace: Duration) -> Option<Exited> {
        let slot = self.children.get_mut(id.0)?;
        let Some(mut r) = slot.take() else {
            return self.exit_of(id).cloned();
        };
        if let Ok(Some(status)) = r.child.try_wait() {
            r.kill_leftovers();
            let e = Exited::of(&r.name, status, false);
            self.exited[id.0] = Some(e.clone());
            return Some(e);
        }
        r.signal(libc::SIGINT);
        let end = Instant::now() + grace;
        let e = loop {
            match r.child.try_wait() {
                Ok(Some(status)) => break Exited::of(&r.name, status, false),
                Ok(None) if Instant::now() < end => std::thread::sleep(Duration::from_millis(10)),
                _ => {
                    r.signal(libc::SIGKILL);
                    let status = r.child.wait().ok();
                    break match status {
                        Some(s) => Exited::of(&r.name, s, true),
                        None => Exited {
                            name: r.name.clone(),
                            code: None,
                            signal: Some(libc::SIGKILL),
                            killed: true,
                        },
                    };
                }
            }
        };
        r.kill_leftovers();
        self.exited[id.0] = Some(e.clone());
        Some(e)
    }

    /// Stops every child still running, newest first (the demo starts rt-loop last, so it
    /// stops first and brings the robot to rest before anything it depends on goes away).
    pub fn stop_all(&mut self, grace: Duration) -> Vec<Exited> {
        let mut v = Vec::new();
        for i in (0..self.children.len()).rev() {
            if self.children[i].is_some()
                && let Some(e) = self.stop(ChildId(i), grace)
            {
                v.push(e);
            }
        }
        v
    }

    /// Every child that has ended, in start order.
    pub fn exited(&self) -> Vec<Exited> {
        self.exited.iter().flatten().cloned().collect()
    }

    /// Number of children still running.
    pub fn running(&mut self) -> usize {
        (0..self.children.len())
            .filter(|&i| self.alive(ChildId(i)))
            .count()
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(2));
    }
}

#[cfg(test)]
mod tests;
