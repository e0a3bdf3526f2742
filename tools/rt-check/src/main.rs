//! `rt-check`: prints what to change on this machine for the real-time stack (exit 0: it is
//! advice; 1 with `--strict` when any check warns or fails; 2 on usage errors), or, with
//! `--units DIR`, writes the stack's systemd units.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;

use rt_check::units::{UnitOptions, generate};
use rt_check::{CpuSet, Options, Report};

/// Checks this machine for FlowCorrect's real-time loop and prints what to change.
#[derive(Debug, Parser)]
#[command(name = "rt-check", version)]
struct Cli {
    /// The loop's CPU (rt-loop's `[rt] cpu` / `--cpu`); default: the last online CPU.
    #[arg(long, value_name = "N")]
    cpu: Option<u32>,
    /// rt-loop's SCHED_FIFO priority (`[rt] priority` / `--priority`).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u32).range(1..=99))]
    priority: u32,
    /// Least RLIMIT_MEMLOCK accepted when it is not unlimited, MiB.
    #[arg(long, value_name = "MIB", default_value_t = 1024)]
    memlock_mib: u64,
    /// Check only this interface's IRQs (the NIC that reaches the robot); default: every
    /// interface with a device.
    #[arg(long, value_name = "IFACE")]
    nic: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Exit 1 when any check warns or fails.
    #[arg(long)]
    strict: bool,
    /// Write the systemd units for --cpu and --priority to DIR (and check nothing).
    #[arg(long, value_name = "DIR")]
    units: Option<PathBuf>,
    /// With --units: the machine's CPUs (`0-3`); default: this machine's online CPUs.
    #[arg(long, value_name = "LIST", requires = "units", value_parser = cpu_list)]
    cpus: Option<CpuSet>,
}

fn cpu_list(s: &str) -> Result<CpuSet, String> {
    let set = CpuSet::parse(s).map_err(|e| e.to_string())?;
    if set.is_empty() {
        return Err("the CPU list is empty".to_owned());
    }
    Ok(set)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(dir) = &cli.units {
        return write_units(&cli, dir);
    }
    let opts = Options {
        cpu: cli.cpu,
        priority: cli.priority,
        memlock_mib: cli.memlock_mib,
        nic: cli.nic.clone(),
    };
    let report = Report::new(&rt_check::probe::probe(), &opts);
    if cli.json {
        println!("{}", report.json());
    } else {
        print!("{}", report.text());
    }
    if cli.strict && report.has_problems() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// Writes the units into `dir` (created if missing): exit 2 when the CPUs do not allow them,
/// 1 when a file cannot be written.
fn write_units(cli: &Cli, dir: &Path) -> ExitCode {
    let cpus = match &cli.cpus {
        Some(c) => c.clone(),
        None => match rt_check::probe::online_cpus() {
            Ok(c) => c,
            Err(e) => {
                eprintln!("rt-check: {e}; give the CPUs with --cpus LIST");
                return ExitCode::from(1);
            }
        },
    };
    let Some(loop_cpu) = cli.cpu.or_else(|| cpus.last()) else {
        eprintln!("rt-check: no CPU to put the loop on");
        return ExitCode::from(2);
    };
    let opts = UnitOptions {
        cpus,
        loop_cpu,
        priority: cli.priority,
    };
    let files = match generate(&opts) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("rt-check: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("rt-check: cannot create {}: {e}", dir.display());
        return ExitCode::from(1);
    }
    for f in &files {
        let path = dir.join(f.name);
        if let Err(e) = std::fs::write(&path, &f.text) {
            eprintln!("rt-check: cannot write {}: {e}", path.display());
            return ExitCode::from(1);
        }
        println!("rt-check: wrote {}", path.display());
    }
    ExitCode::SUCCESS
}
