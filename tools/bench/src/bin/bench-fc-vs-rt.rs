//! FlowCorrect vs the retrain baseline on the same corrections (the paper's Table III): wall
//! time and peak memory of each, each run in its own child process so their peaks are their
//! own, and the number of trainable parameters (`bench::fc_rt`; a child prints its
//! `MethodFigures` as JSON).
//!
//! `bench-fc-vs-rt [--data DIR --base PKG] [--cases 4 --corrections 10 --anchors 5]
//! [--config trainer.toml] [--fc-epochs N] [--rt-epochs N] [--threads N] [--trunk-batch N]`
//!
//! Without `--data`/`--base` it first writes a base policy package of the default size
//! (untrained weights: the cost of training does not depend on them) and, per case, a corrected
//! rollout with `--corrections` corrected chunks and a successful rollout with `--anchors`
//! chunks, each case in its own scene.

use bench::fc_rt::{GenerateOptions, Method, MethodFigures, MethodOptions, generate, run_method};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, Parser)]
struct Args {
    /// Folder of corrected and successful rollouts (generated when absent).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Base policy package (a default-size one is written when absent).
    #[arg(long)]
    base: Option<PathBuf>,
    /// Generated data: cases (scenes).
    #[arg(long, default_value_t = 4)]
    cases: u64,
    /// Generated data: corrected chunks per case.
    #[arg(long, default_value_t = 10)]
    corrections: u64,
    /// Generated data: anchor chunks per case.
    #[arg(long, default_value_t = 5)]
    anchors: u64,
    /// FlowCorrect stage 1 epochs (`trainer correct`'s default when absent).
    #[arg(long, default_value_t = MethodOptions::default().fc_epochs)]
    fc_epochs: usize,
    /// FlowCorrect stage 2 epochs (`trainer correct`'s default when absent).
    #[arg(long, default_value_t = MethodOptions::default().gate_epochs)]
    gate_epochs: usize,
    /// Retrain epochs (`trainer retrain`'s default when absent).
    #[arg(long, default_value_t = MethodOptions::default().rt_epochs)]
    rt_epochs: usize,
    /// ONNX Runtime threads for FlowCorrect's trunk (faer and RT's candle use every core by
    /// default; 2 gives both methods the whole 2-core machine).
    #[arg(long, default_value_t = MethodOptions::default().threads)]
    threads: usize,
    /// Samples per trunk call in FlowCorrect (its working memory is set by this; 0 sizes it
    /// from the policy, as `trainer correct` does).
    #[arg(long, default_value_t = MethodOptions::default().trunk_batch)]
    trunk_batch: usize,
    /// Generated data: a trainer configuration file whose `[policy]` section sizes the base
    /// policy (the default size when absent).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run one method in this process and print its figures as JSON (used by the parent).
    #[arg(long, value_enum)]
    only: Option<Method>,
}

impl Args {
    fn methods(&self) -> MethodOptions {
        MethodOptions {
            fc_epochs: self.fc_epochs,
            gate_epochs: self.gate_epochs,
            rt_epochs: self.rt_epochs,
            threads: self.threads,
            trunk_batch: self.trunk_batch,
        }
    }
}

/// Runs `method` in a child process of this binary on `data` and `base`; returns its figures.
fn run_child(a: &Args, data: &Path, base: &Path, method: Method) -> anyhow::Result<MethodFigures> {
    let out = Command::new(std::env::current_exe()?)
        .arg("--data")
        .arg(data)
        .arg("--base")
        .arg(base)
        .args(["--fc-epochs", &a.fc_epochs.to_string()])
        .args(["--gate-epochs", &a.gate_epochs.to_string()])
        .args(["--rt-epochs", &a.rt_epochs.to_string()])
        .args(["--threads", &a.threads.to_string()])
        .args(["--trunk-batch", &a.trunk_batch.to_string()])
        .args(["--only", method.name()])
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "{} run failed:\n{}",
        method.name(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .map_err(|e| anyhow::anyhow!("{}: figures unreadable: {e}", method.name()))
}

/// Prints the comparison of FlowCorrect's figures and the retrain baseline's.
fn print_comparison(fc: &MethodFigures, rt: &MethodFigures) {
    let kb = |x: u64| x as f64;
    let (tf, tr) = (fc.wall_s, rt.wall_s);
    let (mf, mr) = (kb(fc.peak_rss_kb), kb(rt.peak_rss_kb));
    let (bf, br) = (kb(fc.base_rss_kb), kb(rt.base_rss_kb));
    let (af, ar) = (kb(fc.peak_anon_kb), kb(rt.peak_anon_kb));
    let (abf, abr) = (kb(fc.base_anon_kb), kb(rt.base_anon_kb));
    println!(
        "data: {} corrections, {} anchors",
        fc.corrections, fc.anchors
    );
    println!(
        "method  wall_s   peak_rss_MiB  above_start_MiB  heap_above_start_MiB  trainable_params"
    );
    for (name, t, m, b, an, ab, r) in [
        ("FC", tf, mf, bf, af, abf, fc),
        ("RT", tr, mr, br, ar, abr, rt),
    ] {
        println!(
            "{name}      {t:7.2}  {:12.1}  {:15.1}  {:20.1}  {}",
            m / 1024.0,
            (m - b) / 1024.0,
            (an - ab) / 1024.0,
            r.params
        );
    }
    println!(
        "FC/RT   time {:.3}  memory {:.3}  above the start {:.3}  heap above the start {:.3}",
        tf / tr,
        mf / mr,
        (mf - bf) / (mr - br),
        (af - abf) / (ar - abr)
    );
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    // Generated data lives in a folder removed when main returns (on an error too).
    let mut scratch = None;
    let (data, base) = match (&a.data, &a.base, &a.only) {
        (Some(d), Some(b), _) => (d.clone(), b.clone()),
        (None, None, None) => {
            let dir = tempfile::Builder::new()
                .prefix("bench-fc-vs-rt-")
                .tempdir()?;
            let paths = generate(
                &GenerateOptions {
                    cases: a.cases,
                    corrections: a.corrections,
                    anchors: a.anchors,
                    config: a.config.clone(),
                },
                dir.path(),
            )?;
            scratch = Some(dir);
            paths
        }
        _ => anyhow::bail!("give both --data and --base, or neither"),
    };
    if let Some(m) = a.only {
        let f = run_method(&data, &base, &a.methods(), m)?;
        println!("{}", serde_json::to_string(&f)?);
        return Ok(());
    }
    let fc = run_child(&a, &data, &base, Method::Fc)?;
    let rt = run_child(&a, &data, &base, Method::Rt)?;
    drop(scratch);
    print_comparison(&fc, &rt);
    Ok(())
}
