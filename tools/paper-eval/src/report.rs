//! The report: Fig. 5 and Tables II–IV as Markdown, each with the paper's figures beside
//! ours, the per-cell grids before and after, the stages' times, and every trial as JSON.

use crate::pipeline::TaskResult;
use crate::protocol::{Settings, Variant, wilson};
use crate::reference;
use crate::trials::by_cell;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use tabletop::task::TaskKind;

/// Everything a report is made from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperRun {
    /// The command line that made it.
    pub command: String,
    /// The protocol's settings.
    pub settings: Settings,
    /// Per task, in the order run.
    pub tasks: Vec<TaskResult>,
    /// Wall time of the whole run, s (cached stages count with the time they took).
    pub wall_s: f64,
}

fn kind(t: &TaskResult) -> TaskKind {
    TaskKind::from_name(&t.task).unwrap_or(TaskKind::PickPlace)
}

fn pct(k: usize, n: usize) -> String {
    if n == 0 {
        return "–".into();
    }
    let (lo, hi) = wilson(k, n);
    format!(
        "{:.1} % ({:.0}–{:.0})",
        100.0 * k as f64 / n as f64,
        100.0 * lo,
        100.0 * hi
    )
}

fn frac(k: usize, n: usize) -> f64 {
    if n == 0 { 0.0 } else { k as f64 / n as f64 }
}

/// Mean over tasks of `f(task)` as a percentage (each task's rate weighted equally, as the
/// paper averages).
fn task_mean(run: &PaperRun, f: impl Fn(&TaskResult) -> (usize, usize)) -> f64 {
    let rates: Vec<f64> = run
        .tasks
        .iter()
        .map(|t| {
            let (k, n) = f(t);
            frac(k, n)
        })
        .collect();
    100.0 * rates.iter().sum::<f64>() / rates.len().max(1) as f64
}

fn sum_hard(h: &[(usize, usize)], ood: bool) -> (usize, usize) {
    let n = h.len();
    h.iter()
        .enumerate()
        .filter(|(i, _)| (*i + 1 == n) == ood)
        .fold((0, 0), |(k, m), (_, &(a, b))| (k + a, m + b))
}

/// Table IV's three figures for `variant`: ID-30, ID-hard and OOD-hard success, percent,
/// averaged over the tasks.
pub fn ablation_row(run: &PaperRun, variant: Variant) -> [f64; 3] {
    [
        task_mean(run, |t| t.id30(variant)),
        task_mean(run, |t| sum_hard(&t.hard(variant), false)),
        task_mean(run, |t| sum_hard(&t.hard(variant), true)),
    ]
}

/// ID cells where the base policy had at least 80 % and `variant` fell below the base:
/// (task, cell, base successes, variant successes, trials).
pub fn cells_lost(run: &PaperRun, variant: Variant) -> Vec<(String, usize, usize, usize, usize)> {
    let mut out = Vec::new();
    for t in &run.tasks {
        let base = by_cell(t.records(Variant::Base));
        let after = by_cell(t.records(variant));
        for (&(c, kb, n), &(_, ka, _)) in base.iter().zip(&after) {
            if n > 0 && kb * 10 >= 8 * n && ka < kb {
                out.push((t.task.clone(), c, kb, ka, n));
            }
        }
    }
    out
}

/// The Markdown report.
pub fn markdown(run: &PaperRun) -> String {
    let mut s = String::new();
    let st = &run.settings;
    let _ = writeln!(s, "# The paper's evaluation on the simulated clock\n");
    let _ = writeln!(s, "Made by `{}`.\n", run.command);
    let _ = writeln!(
        s,
        "Seed {}, {} ID cells × {} trials, per hard condition {} corrected rollouts and up to {} \
         anchors, RT {} epochs; whole run {:.0} s ({:.1} min).\n",
        st.seed,
        st.cells.len(),
        st.trials,
        st.corrections,
        st.anchors,
        st.rt_epochs,
        run.wall_s,
        run.wall_s / 60.0
    );
    fig5(&mut s, run);
    table2(&mut s, run);
    table3(&mut s, run);
    table4(&mut s, run);
    cells(&mut s, run);
    stages(&mut s, run);
    s
}

fn fig5(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## Fig. 5: ID-30 success (95 % Wilson interval)\n");
    let _ = writeln!(
        s,
        "| task | Base | FC | RT | paper Base | paper FC | paper RT |\n|---|---|---|---|---|---|---|"
    );
    for t in &run.tasks {
        let p = reference::fig5(kind(t));
        let [b, f, r] = [Variant::Base, Variant::Fc, Variant::Rt].map(|v| {
            let (k, n) = t.id30(v);
            pct(k, n)
        });
        let _ = writeln!(
            s,
            "| {} | {b} | {f} | {r} | {:.1} % | {:.1} % | {:.1} % |",
            t.task,
            100.0 * p[0],
            100.0 * p[1],
            100.0 * p[2]
        );
    }
    let a = [Variant::Base, Variant::Fc, Variant::Rt].map(|v| task_mean(run, |t| t.id30(v)));
    let p = reference::FIG5_AVERAGE;
    let _ = writeln!(
        s,
        "| average | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % |\n",
        a[0],
        a[1],
        a[2],
        100.0 * p[0],
        100.0 * p[1],
        100.0 * p[2]
    );
}

fn table2(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## Table II: the hard conditions\n");
    for t in &run.tasks {
        let _ = writeln!(s, "**{}**: ", t.task);
        for d in &t.data {
            let c = &d.condition;
            let at = match c.cell {
                Some(cell) => format!("cell {cell}"),
                None if c.short_cup => "the short cup".to_string(),
                None => "outside the workspace".to_string(),
            };
            let _ = writeln!(
                s,
                "- {} at ({:+.3}, {:+.3}) m, {at}: the teacher rescued {}/{} corrected rollouts; \
                 anchors: {} kept of {} tried",
                c.name(),
                c.xy[0],
                c.xy[1],
                d.rescued,
                d.corrected,
                d.anchors,
                d.anchor_tries
            );
        }
        let names: Vec<String> = t.selection.conditions.iter().map(|c| c.name()).collect();
        let _ = writeln!(
            s,
            "\n| policy | {} | Σ | paper |\n|---|{}---|---|",
            names.join(" | "),
            "---|".repeat(names.len())
        );
        for v in Variant::ALL {
            let h = t.hard(v);
            let cells: Vec<String> = h.iter().map(|&(k, n)| format!("{k}/{n}")).collect();
            let (k, n) = h.iter().fold((0, 0), |(a, b), &(k, n)| (a + k, b + n));
            let paper = reference::table2(kind(t), v)
                .map(|p| {
                    let txt: Vec<String> = p.iter().map(|k| format!("{k}/10")).collect();
                    format!("{} ({}/40)", txt.join(" "), p.iter().sum::<u32>())
                })
                .unwrap_or_else(|| "–".into());
            let _ = writeln!(
                s,
                "| {} | {} | {k}/{n} | {paper} |",
                v.name(),
                cells.join(" | ")
            );
        }
        s.push('\n');
    }
}

fn table3(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## Table III: training cost on this machine\n");
    let _ = writeln!(
        s,
        "Each variant is trained by the trainer in its own process; wall time and peak resident \
         memory are that process's. The paper's figures are GPU memory and runtime on one RTX \
         4090.\n"
    );
    let _ = writeln!(
        s,
        "| task | variant | wall time | peak memory | paper memory | paper runtime |\n|---|---|---|---|---|---|"
    );
    for t in &run.tasks {
        for r in &t.training {
            let paper = reference::table3(r.variant);
            let (pm, pt) = paper
                .map(|p| {
                    (
                        format!("{:.2} ± {:.2} GB", p.memory_gb.0, p.memory_gb.1),
                        format!("{:.2} ± {:.2} min", p.runtime_min.0, p.runtime_min.1),
                    )
                })
                .unwrap_or_else(|| ("–".into(), "–".into()));
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} s | {:.0} MiB | {pm} | {pt} |",
                t.task,
                r.variant.name(),
                r.wall_s,
                r.peak_rss_mib
            );
        }
    }
    let ratios: Vec<String> = run
        .tasks
        .iter()
        .filter_map(|t| {
            let w = |v| t.training.iter().find(|r| r.variant == v).map(|r| r.wall_s);
            Some(format!(
                "{} {:.3}",
                t.task,
                w(Variant::Fc)? / w(Variant::Rt)?
            ))
        })
        .collect();
    let _ = writeln!(
        s,
        "\nFC / RT wall time: {} (the paper's: {:.2}).\n",
        ratios.join(", "),
        30.24 / 52.93
    );
}

fn table4(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## Table IV: ablations, averaged over the tasks (%)\n");
    let _ = writeln!(
        s,
        "| variant | ID-30 | ID-hard | OOD-hard | paper ID-30 | paper ID-hard | paper OOD-hard |\n|---|---|---|---|---|---|---|"
    );
    for v in Variant::ALL {
        let o = ablation_row(run, v);
        let p = reference::table4(v);
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} |",
            v.name(),
            o[0],
            o[1],
            o[2],
            p[0],
            p[1],
            p[2]
        );
    }
    let fc = ablation_row(run, Variant::Fc)[0];
    let ng = ablation_row(run, Variant::FcNoGate)[0];
    let _ = writeln!(
        s,
        "\nThe gate ablation: ID-30 {fc:.1} % with the gate, {ng:.1} % without ({}; the paper: \
         65.00 → 54.17).\n",
        if ng < fc {
            "the paper's direction"
        } else {
            "not the paper's direction"
        }
    );
}

fn cells(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## ID cells, Base → FC\n");
    for t in &run.tasks {
        let base = by_cell(t.records(Variant::Base));
        let fc = by_cell(t.records(Variant::Fc));
        let row: Vec<String> = base
            .iter()
            .zip(&fc)
            .map(|(&(c, kb, n), &(_, kf, _))| format!("{c}: {kb}→{kf}/{n}"))
            .collect();
        let _ = writeln!(s, "- {}: {}", t.task, row.join(", "));
    }
    for v in [Variant::Fc, Variant::Rt] {
        let lost = cells_lost(run, v);
        let txt: Vec<String> = lost
            .iter()
            .map(|(t, c, b, a, n)| format!("{t} cell {c} {b}→{a}/{n}"))
            .collect();
        let _ = writeln!(
            s,
            "\nCells where the base had ≥ 80 % and {} is below it: {}.",
            v.name(),
            if txt.is_empty() {
                "none".to_string()
            } else {
                txt.join(", ")
            }
        );
    }
    s.push('\n');
}

fn stages(s: &mut String, run: &PaperRun) {
    let _ = writeln!(s, "## Stages (wall time, s)\n");
    for t in &run.tasks {
        let parts: Vec<String> = t
            .stages
            .iter()
            .map(|st| {
                format!(
                    "{} {:.1}{}",
                    st.stage,
                    st.wall_s,
                    if st.cached { " (cached)" } else { "" }
                )
            })
            .collect();
        let total: f64 = t.stages.iter().map(|st| st.wall_s).sum();
        let _ = writeln!(s, "- {} ({total:.0} s): {}", t.task, parts.join(", "));
    }
}
