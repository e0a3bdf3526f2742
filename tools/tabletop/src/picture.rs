//! A picture of a point cloud and a TCP path: a top view (x–y) and a front view (x–z), points
//! coloured by height, the path in red.

use plotters::prelude::*;
use std::path::Path;

/// What to draw.
pub struct PictureInput<'a> {
    /// Caption.
    pub title: &'a str,
    /// Points, base frame, m.
    pub points: &'a [[f32; 3]],
    /// TCP path, base frame, m.
    pub path: &'a [[f64; 3]],
}

fn colour(z: f64) -> RGBColor {
    let t = (z / 0.12).clamp(0.0, 1.0);
    RGBColor(
        (40.0 + 200.0 * t) as u8,
        (90.0 + 100.0 * (1.0 - t)) as u8,
        (220.0 * (1.0 - t)) as u8,
    )
}

/// Draw the picture into a PNG at `out`.
pub fn draw(input: &PictureInput<'_>, out: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(out, (1400, 720)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(input.title, ("sans-serif", 24))?;
    let (left, right) = root.split_horizontally(700);
    let views: [(&str, usize, usize, (f64, f64)); 2] = [
        ("top view (x, y)", 0, 1, (-0.95, -0.45)),
        ("front view (x, z)", 0, 2, (-0.02, 0.36)),
    ];
    for ((caption, a, b, range), area) in views.into_iter().zip([left, right]) {
        let mut chart = ChartBuilder::on(&area)
            .caption(caption, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.15f64..0.40f64, range.0..range.1)?;
        chart
            .configure_mesh()
            .x_desc("x, m")
            .y_desc(if b == 1 { "y, m" } else { "z, m" })
            .draw()?;
        chart.draw_series(input.points.iter().map(|p| {
            let c = colour(p[2] as f64);
            Circle::new((p[a] as f64, p[b] as f64), 2, c.filled())
        }))?;
        chart.draw_series(LineSeries::new(
            input.path.iter().map(|p| (p[a], p[b])),
            RED.stroke_width(2),
        ))?;
        if let (Some(s), Some(e)) = (input.path.first(), input.path.last()) {
            chart.draw_series([
                Circle::new((s[a], s[b]), 5, GREEN.filled()),
                Circle::new((e[a], e[b]), 5, BLACK.filled()),
            ])?;
        }
    }
    root.present()?;
    Ok(())
}
