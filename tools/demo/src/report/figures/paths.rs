//! The trajectories picture: executed versus policy paths, top view and height over time.

use super::super::{Phase, ReportInput, StoryEpisode};
use super::{FONT, pe};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// A named, coloured path of (x, y, z) points.
type Path3 = (String, RGBColor, Vec<(f64, f64, f64)>);

fn path_of(
    e: &StoryEpisode,
    pick: impl Fn(&shm_types::episode::StepRecord) -> Option<[f32; 10]>,
) -> Vec<(f64, f64, f64)> {
    e.episode
        .steps
        .iter()
        .filter_map(|s| pick(s).map(|v| (v[0] as f64, v[1] as f64, v[2] as f64)))
        .collect()
}

/// Executed versus policy (uncorrected) paths: top view and height over time, for the first
/// corrected rollout and the first rollout with the adapter at the same position.
pub fn trajectories(path: &Path, input: &ReportInput) -> anyhow::Result<()> {
    let (position, series) = trajectory_series(input)?;
    let [x, y, z] = padded_bounds(&series);
    let root = BitMapBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let (left, right) = root.split_horizontally(600);
    top_view(&left, &position, &series, x, y)?;
    height_over_time(&right, &series, z)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// The position drawn (that of the first corrected rollout, else of the first rollout before
/// the adapter) and its non-empty paths: executed before the adapter, the corrected rollout's
/// policy and executed paths, executed with the adapter.
fn trajectory_series(input: &ReportInput) -> anyhow::Result<(String, Vec<Path3>)> {
    let corrected = input
        .episodes
        .iter()
        .find(|e| e.phase == Phase::Corrected && e.corrected_steps() > 0);
    let before = input.episodes.iter().find(|e| e.phase == Phase::Before);
    let focus = corrected
        .or(before)
        .ok_or_else(|| anyhow::anyhow!("no rollout to draw"))?;
    let first_at = |phase| {
        input
            .episodes
            .iter()
            .find(|e| e.phase == phase && e.position == focus.position)
    };
    let mut series: Vec<Path3> = Vec::new();
    if let Some(b) = first_at(Phase::Before) {
        series.push((
            format!("{} executed (base)", b.name),
            RGBColor(200, 80, 60),
            path_of(b, |s| Some(s.executed)),
        ));
    }
    if focus.phase == Phase::Corrected {
        series.push((
            format!("{} policy a_base", focus.name),
            RGBColor(150, 150, 150),
            path_of(focus, |s| s.a_base),
        ));
        series.push((
            format!("{} executed a_base ⊕ b", focus.name),
            RGBColor(40, 90, 200),
            path_of(focus, |s| Some(s.executed)),
        ));
    }
    if let Some(a) = first_at(Phase::After) {
        series.push((
            format!("{} executed (adapter)", a.name),
            RGBColor(60, 140, 80),
            path_of(a, |s| Some(s.executed)),
        ));
    }
    series.retain(|s| !s.2.is_empty());
    anyhow::ensure!(!series.is_empty(), "no steps recorded");
    Ok((focus.position.clone(), series))
}

/// The x, y and z ranges of the paths, each padded by 8 % (at least 1 cm) on both sides.
fn padded_bounds(series: &[Path3]) -> [Range<f64>; 3] {
    let (mut x0, mut x1, mut y0, mut y1, mut z0, mut z1) =
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y, z) in series.iter().flat_map(|s| s.2.iter()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
        z0 = z0.min(z);
        z1 = z1.max(z);
    }
    let pad = |a: f64, b: f64| {
        let m = ((b - a) * 0.08).max(0.01);
        (a - m)..(b + m)
    };
    [pad(x0, x1), pad(y0, y1), pad(z0, z1)]
}

/// The top view (y against x) of the paths, with their legend.
fn top_view(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    position: &str,
    series: &[Path3],
    x: Range<f64>,
    y: Range<f64>,
) -> anyhow::Result<()> {
    let mut top = ChartBuilder::on(area)
        .caption(format!("Top view at the {position} position"), (FONT, 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x, y)
        .map_err(pe)?;
    top.configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(pe)?;
    for (name, color, pts) in series {
        let c = *color;
        top.draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.1)),
            c.stroke_width(2),
        ))
        .map_err(pe)?
        .label(name.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    top.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 12))
        .draw()
        .map_err(pe)?;
    Ok(())
}

/// The height of the paths over the episode (one step each 0.1 s).
fn height_over_time(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    series: &[Path3],
    z: Range<f64>,
) -> anyhow::Result<()> {
    let steps_max = series.iter().map(|s| s.2.len()).max().unwrap_or(1) as f64;
    let mut height = ChartBuilder::on(area)
        .caption("Height over the episode", (FONT, 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..steps_max / 10.0, z)
        .map_err(pe)?;
    height
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("z (m)")
        .draw()
        .map_err(pe)?;
    for (_, color, pts) in series {
        height
            .draw_series(LineSeries::new(
                pts.iter().enumerate().map(|(i, p)| (i as f64 / 10.0, p.2)),
                color.stroke_width(2),
            ))
            .map_err(pe)?;
    }
    Ok(())
}
