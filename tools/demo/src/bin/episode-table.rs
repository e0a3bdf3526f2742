//! Prints an episode file as a table at 10 Hz: per executed step its time, executed position
//! and gripper, the measured TCP position, the correction mask and chunk index; then the meta
//! (kind, outcome, labels). For looking at what a rollout or a demonstration did.

use clap::Parser;
use shm_types::dims::ACTION_PERIOD_NS;
use shm_types::episode::{ChunkRecord, Episode};
use std::io::{BufWriter, ErrorKind, Write};
use std::path::PathBuf;

/// Print an episode's steps as a table.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Episode file (MCAP) to read.
    episode: PathBuf,
    /// Print every n-th step.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Also print the 6D rotation (the first two columns of the rotation matrix) executed and
    /// measured: for tasks that turn the wrist.
    #[arg(long)]
    rotation: bool,
    /// Print one line per chunk instead of the steps: its first executed row, gate α, adapter,
    /// and the largest distance between two consecutive rows (0.1 s apart) with where it is,
    /// which inference's run-time guard compares with its limit, and the seam: how far the
    /// chunk's first executed row is from where the chunk before it put the target at that
    /// moment (the jump the seam's blend must make).
    #[arg(long)]
    chunks: bool,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let ep = Episode::read(&a.episode)?;
    let printed = if a.chunks {
        print_chunks(&ep)
    } else {
        print(&ep, a.every.max(1), a.rotation)
    };
    match printed {
        // A reader that stops early (`| head`) is not an error.
        Err(e) if e.kind() == ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

/// Distance between the positions (first three values) of `a` and `b`, m.
fn distance(a: &[f32], b: &[f32]) -> f32 {
    (0..3).map(|k| (b[k] - a[k]).powi(2)).sum::<f32>().sqrt()
}

/// The largest distance between two consecutive rows' positions, m, and the first of the two.
fn largest_row_step(rows: &[shm_types::episode::Vec10]) -> Option<(f32, usize)> {
    rows.windows(2)
        .enumerate()
        .map(|(i, w)| (distance(&w[0], &w[1]), i))
        .max_by(|a, b| a.0.total_cmp(&b.0))
}

/// Position of chunk `c`'s base actions at `t_ns`, interpolated linearly between its rows
/// (row k due at `start + (k − first) · 0.1 s`, held at both ends).
fn chunk_position_at(c: &ChunkRecord, t_ns: u64) -> Option<[f32; 3]> {
    let last = c.a_base.len().checked_sub(1)?;
    let first = (c.first_index as usize).min(last);
    let since = t_ns as f64 - c.start_stamp_ns as f64;
    let k = (first as f64 + since / ACTION_PERIOD_NS as f64).clamp(first as f64, last as f64);
    let (i, s) = (k.floor() as usize, (k - k.floor()) as f32);
    let j = (i + 1).min(last);
    let (a, b) = (&c.a_base[i], &c.a_base[j]);
    Some([0, 1, 2].map(|d| a[d] + (b[d] - a[d]) * s))
}

/// The seam's jump, m: from where chunk `prev` puts the target when `c` starts to `c`'s first
/// executed row.
fn seam_jump(prev: &ChunkRecord, c: &ChunkRecord) -> Option<f32> {
    let before = chunk_position_at(prev, c.start_stamp_ns)?;
    let after = chunk_position_at(c, c.start_stamp_ns)?;
    Some(distance(&before, &after))
}

/// One line per chunk: sequence, first executed row, gate, adapter, largest row step, the
/// seam's jump from the chunk before.
fn print_chunks(ep: &Episode) -> std::io::Result<()> {
    let mut out = BufWriter::new(std::io::stdout().lock());
    print_summary(&mut out, ep)?;
    writeln!(
        out,
        "{:>6} {:>5} {:>6} {:>5} {:>16} {:>12} {:>8} {:>8}",
        "seq", "first", "alpha", "open", "adapter", "max step mm", "at rows", "seam mm"
    )?;
    let mut prev: Option<&ChunkRecord> = None;
    for c in &ep.chunks {
        let (step, row) = largest_row_step(&c.a_base).unwrap_or((f32::NAN, 0));
        let seam = prev.and_then(|p| seam_jump(p, c)).unwrap_or(f32::NAN);
        writeln!(
            out,
            "{:>6} {:>5} {:>6.2} {:>5} {:>16x} {:>12.1} {:>5}-{:<2} {:>8.1}",
            c.seq,
            c.first_index,
            c.gate_alpha,
            c.gate_open,
            c.adapter_id,
            1000.0 * step,
            row,
            row + 1,
            1000.0 * seam
        )?;
        prev = Some(c);
    }
    out.flush()
}

/// The episode's meta, its sizes and its chunks' gate α.
fn print_summary(out: &mut impl Write, ep: &Episode) -> std::io::Result<()> {
    writeln!(
        out,
        "{}: {:?}, outcome {:?}, seed {}, labels {:?}",
        ep.meta.task, ep.meta.kind, ep.meta.outcome, ep.meta.seed, ep.meta.labels
    )?;
    writeln!(
        out,
        "{} observations, {} steps, {} chunks{}",
        ep.observations.len(),
        ep.steps.len(),
        ep.chunks.len(),
        if ep.truncated { " (truncated)" } else { "" }
    )?;
    if !ep.chunks.is_empty() {
        let open = ep.chunks.iter().filter(|c| c.gate_open).count();
        let alphas: Vec<String> = ep
            .chunks
            .iter()
            .map(|c| format!("{:.2}", c.gate_alpha))
            .collect();
        writeln!(
            out,
            "gate open in {open}/{} chunks; α per chunk: {}",
            ep.chunks.len(),
            alphas.join(" ")
        )?;
    }
    Ok(())
}

fn print(ep: &Episode, every: usize, rotation: bool) -> std::io::Result<()> {
    let mut out = BufWriter::new(std::io::stdout().lock());
    print_summary(&mut out, ep)?;
    let t0 = ep.steps.first().map_or(0, |s| s.stamp_ns);
    writeln!(
        out,
        "{:>7} {:>8} {:>8} {:>8} {:>5} {:>8} {:>8} {:>8} {:>5} {:>5} {:>4} {:>7}",
        "t s",
        "exec x",
        "exec y",
        "exec z",
        "grip",
        "meas x",
        "meas y",
        "meas z",
        "mgrip",
        "chunk",
        "idx",
        "dev mm"
    )?;
    if rotation {
        writeln!(
            out,
            "{:>7} rotation executed (r0..r5) / measured (r0..r5)",
            ""
        )?;
    }
    for s in ep.steps.iter().step_by(every) {
        let e = s.executed;
        let m = s.measured.unwrap_or([f32::NAN; 10]);
        writeln!(
            out,
            "{:>7.2} {:>8.4} {:>8.4} {:>8.4} {:>5.2} {:>8.4} {:>8.4} {:>8.4} {:>5.2} {:>5} {:>4} {:>7.1}{}",
            (s.stamp_ns.saturating_sub(t0)) as f64 * 1e-9,
            e[0],
            e[1],
            e[2],
            e[9],
            m[0],
            m[1],
            m[2],
            m[9],
            s.chunk_seq,
            s.index_in_chunk,
            s.control.map_or(f64::NAN, |c| c.max_deviation_m * 1e3),
            if s.mask { " corrected" } else { "" }
        )?;
        if rotation {
            let r = |v: &[f32; 10]| {
                v[3..9]
                    .iter()
                    .map(|x| format!("{x:7.4}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            writeln!(out, "{:>7} {} / {}", "", r(&e), r(&m))?;
        }
    }
    out.flush()
}
