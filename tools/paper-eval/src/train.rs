//! Training the compared variants with the trainer itself, each in a process of its own (as a
//! deployment runs it), so its wall time and peak resident memory are its own: the process is
//! reaped with `wait4`, whose `ru_maxrss` is the child's peak.

use crate::protocol::{Settings, Variant};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// What one training run cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainRun {
    /// The variant trained.
    pub variant: Variant,
    /// Wall time of the trainer process, s.
    pub wall_s: f64,
    /// Its peak resident memory, MiB.
    pub peak_rss_mib: f64,
    /// The package it wrote (an adapter for FC variants, a policy for RT variants).
    pub package: PathBuf,
    /// The trainer's command line, for the report.
    pub command: String,
}

/// The trainer's arguments that train `variant` from the episodes in `data` over the base
/// package `base` into `out` (`None` for the base policy, which is not retrained here).
pub fn trainer_args(
    variant: Variant,
    settings: &Settings,
    seed: u64,
    data: &Path,
    base: &Path,
    out: &Path,
    threads: usize,
) -> Option<Vec<String>> {
    let s = |p: &Path| p.display().to_string();
    let mut a: Vec<String> = match variant {
        Variant::Base => return None,
        Variant::Fc | Variant::FcNoGate | Variant::FcNoRollouts => {
            let mut a = vec!["correct".into(), "--threads".into(), threads.to_string()];
            if let Some((stage1, gate)) = settings.fc_epochs {
                a.extend(["--epochs".into(), stage1.to_string()]);
                a.extend(["--gate-epochs".into(), gate.to_string()]);
            }
            a
        }
        Variant::Rt | Variant::RtNoRollouts => vec![
            "retrain".into(),
            "--epochs".into(),
            settings.rt_epochs.to_string(),
        ],
    };
    a.extend(["--data".into(), s(data), "--base".into(), s(base)]);
    a.extend(["--out".into(), s(out), "--seed".into(), seed.to_string()]);
    match variant {
        Variant::FcNoGate => a.push("--no-gate".into()),
        Variant::FcNoRollouts | Variant::RtNoRollouts => a.push("--no-anchors".into()),
        _ => {}
    }
    Some(a)
}

/// Runs the trainer binary `trainer` with `args`, its output into `log`; fails when it exits
/// unsuccessfully (the log's path in the error).
pub fn run_trainer(
    trainer: &Path,
    variant: Variant,
    args: &[String],
    package: &Path,
    log: &Path,
) -> anyhow::Result<TrainRun> {
    let file = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let err = file.try_clone().context("duplicating the log file")?;
    let start = Instant::now();
    let child = Command::new(trainer)
        .args(args)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", trainer.display()))?;
    let (status, maxrss_kib) = wait_with_rusage(child.id())?;
    let wall_s = start.elapsed().as_secs_f64();
    anyhow::ensure!(
        status == 0,
        "{} {} exited with status {status}; its output is in {}",
        trainer.display(),
        args.join(" "),
        log.display()
    );
    Ok(TrainRun {
        variant,
        wall_s,
        peak_rss_mib: maxrss_kib as f64 / 1024.0,
        package: package.to_path_buf(),
        command: format!("trainer {}", args.join(" ")),
    })
}

/// Reaps process `pid`: its exit status (or 128 + the signal that killed it) and its peak
/// resident set, KiB.
fn wait_with_rusage(pid: u32) -> anyhow::Result<(i32, i64)> {
    let pid = libc::pid_t::try_from(pid).context("a process id beyond pid_t")?;
    let mut status: libc::c_int = 0;
    // SAFETY: an all-zero rusage is a valid value of this plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: `status` and `usage` are valid, writable and outlive the call; `pid` is our
        // own unreaped child (std's Child never waits on it after this).
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if r == pid {
            break;
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e).context("waiting for the trainer");
        }
    }
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        128 + libc::WTERMSIG(status)
    };
    Ok((code, usage.ru_maxrss))
}
