//! The report's pictures (plotters, PNG): Fig. 5 with the paper's bars beside ours, and the
//! per-cell success of the base policy and FC on each task's 6 × 5 grid.

use crate::pipeline::TaskResult;
use crate::protocol::Variant;
use crate::reference;
use crate::report::PaperRun;
use crate::trials::by_cell;
use plotters::prelude::*;
use std::path::Path;
use tabletop::task::TaskKind;

fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

const FONT: &str = "sans-serif";
const COLORS: [RGBColor; 3] = [
    RGBColor(150, 150, 150),
    RGBColor(200, 70, 60),
    RGBColor(60, 140, 80),
];

fn rate(t: &TaskResult, v: Variant) -> f64 {
    let (k, n) = t.id30(v);
    if n == 0 { 0.0 } else { k as f64 / n as f64 }
}

/// Fig. 5: ID-30 success of Base, FC and RT per task and on average, ours solid and the
/// paper's as outlines beside them.
pub fn fig5(path: &Path, run: &PaperRun) -> anyhow::Result<()> {
    let mut groups: Vec<(String, [f64; 3], [f64; 3])> = run
        .tasks
        .iter()
        .map(|t| {
            let k = TaskKind::from_name(&t.task).unwrap_or(TaskKind::PickPlace);
            let ours = [Variant::Base, Variant::Fc, Variant::Rt].map(|v| rate(t, v));
            (t.task.clone(), ours, reference::fig5(k))
        })
        .collect();
    let n = groups.len().max(1) as f64;
    let mean = |i: usize| groups.iter().map(|g| g.1[i]).sum::<f64>() / n;
    let avg = [mean(0), mean(1), mean(2)];
    groups.push(("average".into(), avg, reference::FIG5_AVERAGE));
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "ID-30 success: ours (filled) and the paper's (outline)",
            (FONT, 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..groups.len() as f64, 0f64..1.0)
        .map_err(pe)?;
    let names: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 0.01 && i < names.len() {
                names[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc("success rate")
        .draw()
        .map_err(pe)?;
    for (j, (name, color)) in ["Base", "FC", "RT"].iter().zip(COLORS).enumerate() {
        let w = 0.13;
        let ours = groups.iter().enumerate().map(|(i, g)| {
            let x0 = i as f64 + 0.1 + j as f64 * 2.0 * w;
            Rectangle::new([(x0, 0.0), (x0 + w, g.1[j].max(0.003))], color.filled())
        });
        chart
            .draw_series(ours)
            .map_err(pe)?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.filled()));
        let paper = groups.iter().enumerate().map(|(i, g)| {
            let x0 = i as f64 + 0.1 + (j as f64 * 2.0 + 1.0) * w;
            Rectangle::new([(x0, 0.0), (x0 + w, g.2[j])], color.stroke_width(2))
        });
        chart.draw_series(paper).map_err(pe)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// Per task, the 6 × 5 grid of ID success (rows along y, columns along x), Base and FC side
/// by side, each cell shaded by its rate and labelled with its count.
pub fn heat_map(path: &Path, run: &PaperRun) -> anyhow::Result<()> {
    let rows = run.tasks.len().max(1);
    let root = BitMapBackend::new(path, (720, 260 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let panels = root.split_evenly((rows, 2));
    for (i, t) in run.tasks.iter().enumerate() {
        for (j, v) in [Variant::Base, Variant::Fc].into_iter().enumerate() {
            let area = &panels[i * 2 + j];
            let cells = by_cell(t.records(v));
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} · {}", t.task, v.name()), (FONT, 16))
                .margin(8)
                .build_cartesian_2d(0i32..5, 0i32..6)
                .map_err(pe)?;
            for &(c, k, n) in &cells {
                let (r, col) = ((c / 5) as i32, (c % 5) as i32);
                let f = if n == 0 { 0.0 } else { k as f64 / n as f64 };
                let shade = RGBColor(
                    (230.0 - 170.0 * f) as u8,
                    (90.0 + 120.0 * f) as u8,
                    (80.0 + 20.0 * f) as u8,
                );
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(col, r), (col + 1, r + 1)],
                        shade.filled(),
                    )))
                    .map_err(pe)?;
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("{k}/{n}"),
                        (col, r + 1),
                        (FONT, 13),
                    )))
                    .map_err(pe)?;
            }
        }
    }
    root.present().map_err(pe)?;
    Ok(())
}
