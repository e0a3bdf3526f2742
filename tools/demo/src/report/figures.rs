//! The report's pictures (plotters, PNG).

use super::{Phase, ReportInput, positions, success_of};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

mod paths;

pub use paths::trajectories;

/// A picture writer: draws `input` into the PNG at the path.
pub type Figure = fn(&Path, &ReportInput) -> anyhow::Result<()>;

fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

const FONT: &str = "sans-serif";

/// A chart of f64 against f64 on a bitmap.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Bars of the success rate per position, before (base policy) and after (with the adapter).
pub fn success_before_after(path: &Path, input: &ReportInput) -> anyhow::Result<()> {
    let pos = positions(input);
    anyhow::ensure!(!pos.is_empty(), "no episodes");
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Success rate before and after the adapter", (FONT, 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..pos.len() as f64, 0f64..1.05)
        .map_err(pe)?;
    let names = pos.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(pos.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 0.01 && i < names.len() {
                format!("{} position", names[i])
            } else {
                String::new()
            }
        })
        .y_desc("success rate")
        .draw()
        .map_err(pe)?;
    let bars = [
        (Phase::Before, RGBColor(200, 80, 60), 0.15),
        (Phase::After, RGBColor(60, 140, 80), 0.52),
    ];
    for (phase, color, left) in bars {
        success_bars(&mut chart, input, &pos, phase, color, left)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// The success bars of one phase, `left` into each position's slot, each with its count
/// (successes/episodes) above it; positions without episodes of the phase get none.
fn success_bars(
    chart: &mut Chart<'_, '_>,
    input: &ReportInput,
    pos: &[String],
    phase: Phase,
    color: RGBColor,
    left: f64,
) -> anyhow::Result<()> {
    let mut rects = Vec::new();
    for (i, p) in pos.iter().enumerate() {
        let (s, n) = success_of(input, phase, p);
        if n == 0 {
            continue;
        }
        let r = s as f64 / n as f64;
        let x0 = i as f64 + left;
        rects.push(Rectangle::new(
            [(x0, 0.0), (x0 + 0.33, r.max(0.005))],
            color.filled(),
        ));
    }
    chart
        .draw_series(rects)
        .map_err(pe)?
        .label(format!(
            "{} ({})",
            phase.name(),
            if phase == Phase::Before {
                "base policy"
            } else {
                "with adapter"
            }
        ))
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.filled()));
    for (i, p) in pos.iter().enumerate() {
        let (s, n) = success_of(input, phase, p);
        if n > 0 {
            let x = i as f64 + left + 0.08;
            let y = (s as f64 / n as f64).max(0.005) + 0.02;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{s}/{n}"),
                    (x, y),
                    (FONT, 16),
                )))
                .map_err(pe)?;
        }
    }
    Ok(())
}

/// Seconds from `t0` to `ns` (0 before it).
fn secs_since(t0: u64, ns: u64) -> f64 {
    ns.saturating_sub(t0) as f64 / 1e9
}

/// Gate α per chunk and correction activity per step over the run, episodes marked.
pub fn gate_activity(path: &Path, input: &ReportInput) -> anyhow::Result<()> {
    let t0 = input
        .episodes
        .iter()
        .flat_map(|e| {
            e.episode
                .chunks
                .iter()
                .map(|c| c.start_stamp_ns)
                .chain(e.episode.steps.iter().map(|s| s.stamp_ns))
        })
        .min()
        .ok_or_else(|| anyhow::anyhow!("no chunks recorded"))?;
    let secs = |ns: u64| secs_since(t0, ns);
    let t_end = input
        .episodes
        .iter()
        .flat_map(|e| {
            e.episode
                .steps
                .iter()
                .map(|s| secs(s.stamp_ns))
                .chain(e.episode.chunks.iter().map(|c| secs(c.start_stamp_ns)))
        })
        .fold(1.0f64, f64::max);
    let root = BitMapBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Gate activity and corrections over the run", (FONT, 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..t_end * 1.02, -0.15f64..1.1)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("time since the first rollout (s)")
        .y_desc("gate α")
        .draw()
        .map_err(pe)?;
    episode_shades(&mut chart, input, t0)?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, 0.5), (t_end * 1.02, 0.5)],
            BLACK.mix(0.4),
        ))
        .map_err(pe)?
        .label("threshold 0.5")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.4)));
    gate_alphas(&mut chart, input, t0)?;
    corrected_steps(&mut chart, input, t0)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::MiddleRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// Each episode's span as an alternately shaded band, named by its phase and position.
fn episode_shades(chart: &mut Chart<'_, '_>, input: &ReportInput, t0: u64) -> anyhow::Result<()> {
    let secs = |ns: u64| secs_since(t0, ns);
    for (i, e) in input.episodes.iter().enumerate() {
        let Some(first) = e.episode.steps.first().map(|s| secs(s.stamp_ns)) else {
            continue;
        };
        let last = e
            .episode
            .steps
            .last()
            .map(|s| secs(s.stamp_ns))
            .unwrap_or(first);
        let shade = if i % 2 == 0 {
            RGBColor(235, 235, 245)
        } else {
            RGBColor(245, 245, 235)
        };
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(first, -0.15), (last, 1.1)],
                shade.filled(),
            )))
            .map_err(pe)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{} {}", e.phase.name(), e.position),
                (first + 0.1, 1.07),
                (FONT, 11),
            )))
            .map_err(pe)?;
    }
    Ok(())
}

/// The gate α of every chunk, filled where the adapted head ran.
fn gate_alphas(chart: &mut Chart<'_, '_>, input: &ReportInput, t0: u64) -> anyhow::Result<()> {
    let secs = |ns: u64| secs_since(t0, ns);
    let alphas: Vec<(f64, f64, bool)> = input
        .episodes
        .iter()
        .flat_map(|e| {
            e.episode
                .chunks
                .iter()
                .map(|c| (secs(c.start_stamp_ns), c.gate_alpha as f64, c.gate_open))
        })
        .collect();
    let blue = RGBColor(40, 90, 200);
    chart
        .draw_series(alphas.iter().map(|&(t, a, open)| {
            let style = if open {
                blue.filled()
            } else {
                blue.mix(0.5).stroke_width(1)
            };
            Circle::new((t, a), 3, style)
        }))
        .map_err(pe)?
        .label("gate α per chunk (filled: adapted head ran)")
        .legend(move |(x, y)| Circle::new((x + 8, y), 3, blue.filled()));
    Ok(())
}

/// A mark below the axis at every corrected step (mask set).
fn corrected_steps(chart: &mut Chart<'_, '_>, input: &ReportInput, t0: u64) -> anyhow::Result<()> {
    let red = RGBColor(200, 60, 60);
    chart
        .draw_series(
            input
                .episodes
                .iter()
                .flat_map(|e| {
                    e.episode
                        .steps
                        .iter()
                        .filter(|s| s.mask)
                        .map(|s| secs_since(t0, s.stamp_ns))
                })
                .map(|t| Rectangle::new([(t - 0.04, -0.13), (t + 0.04, -0.05)], red.filled())),
        )
        .map_err(pe)?
        .label("corrected step (mask)")
        .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 12, y + 4)], red.filled()));
    Ok(())
}

/// Histogram counts of `values` over `bins` equal bins from 0 to `hi`; values above `hi`
/// go into the last bin.
pub fn histogram(values: &[f64], bins: usize, hi: f64) -> Vec<usize> {
    let mut h = vec![0; bins.max(1)];
    let w = hi / h.len() as f64;
    for &v in values.iter().filter(|v| v.is_finite()) {
        let i = ((v.max(0.0) / w) as usize).min(h.len() - 1);
        h[i] += 1;
    }
    h
}

/// Histogram of the wake-up latency (p99 and max of every telemetry window) of the 125 Hz
/// loop.
pub fn jitter_histogram(path: &Path, input: &ReportInput) -> anyhow::Result<()> {
    anyhow::ensure!(!input.telemetry.is_empty(), "no telemetry received");
    let p99: Vec<f64> = input.telemetry.iter().map(|t| t.wake_p99_us).collect();
    let max: Vec<f64> = input.telemetry.iter().map(|t| t.wake_max_us).collect();
    let top = max.iter().chain(&p99).cloned().fold(10.0f64, f64::max);
    let hi = (top * 1.05 / 10.0).ceil() * 10.0;
    let bins = 40;
    let hp = histogram(&p99, bins, hi);
    let hm = histogram(&max, bins, hi);
    let ymax = hp.iter().chain(&hm).cloned().max().unwrap_or(1) as f64 * 1.1;
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "125 Hz loop wake-up latency ({} telemetry windows)",
                input.telemetry.len()
            ),
            (FONT, 20),
        )
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..hi, 0f64..ymax.max(1.0))
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("wake-up latency past the deadline (µs)")
        .y_desc("windows")
        .draw()
        .map_err(pe)?;
    let w = hi / bins as f64;
    let series = [
        ("p99 of the window", RGBColor(40, 90, 200), &hp),
        ("max of the window", RGBColor(200, 80, 60), &hm),
    ];
    for (k, (name, color, h)) in series.into_iter().enumerate() {
        let off = k as f64 * w * 0.5;
        chart
            .draw_series(
                h.iter()
                    .enumerate()
                    .filter(|(_, n)| **n > 0)
                    .map(|(i, &n)| {
                        let x = i as f64 * w + off;
                        Rectangle::new([(x, 0.0), (x + w * 0.5, n as f64)], color.filled())
                    }),
            )
            .map_err(pe)?
            .label(name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(())
}
