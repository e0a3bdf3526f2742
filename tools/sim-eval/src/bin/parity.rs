//! Live against simulated-clock parity (see `sim_eval::parity`): the same policy, adapter,
//! cells and scene seeds on both, the success rates per cell side by side.

use clap::Parser;
use sim_eval::parity::{ParityArgs, run};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

fn main() -> ExitCode {
    let args = ParityArgs::parse();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)) {
        eprintln!("parity: error: {e}");
        return ExitCode::FAILURE;
    }
    match run(&args, &stop) {
        Ok(p) => {
            print!("{}", p.table());
            if let Some(g) = p.largest_gap() {
                println!("largest gap in successes per cell: {g}");
            }
            if let Some(why) = &p.live_failure {
                println!("the live side stopped early: {why}");
                return ExitCode::FAILURE;
            }
            println!(
                "parity: written to {}",
                args.out.join("parity.md").display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("parity: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
