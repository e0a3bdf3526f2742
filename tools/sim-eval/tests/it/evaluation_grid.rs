//! The grid evaluation: seeds differ per cell and trial and repeat per evaluation seed; a cell
//! counts successes; the table prints one row per y position.

use sim_eval::evaluation::grid::{GRID_COLS, GRID_ROWS, GridResult, trial_seed};
use sim_eval::evaluation::{ExpertChunkSource, GridOptions, evaluate_cell};
use tabletop::expert::Style;
use tabletop::task::{TaskGeometry, TaskKind, grid_placements};

#[test]
fn trial_seeds_are_distinct_and_repeatable() {
    let mut seen = std::collections::HashSet::new();
    for cell in 0..GRID_ROWS * GRID_COLS {
        for t in 0..10 {
            assert!(seen.insert(trial_seed(1, cell, t)));
            assert_eq!(trial_seed(1, cell, t), trial_seed(1, cell, t));
        }
    }
    assert_ne!(trial_seed(1, 0, 0), trial_seed(2, 0, 0));
}

#[test]
fn cells_count_successes_and_the_table_shows_them() {
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let cells = grid_placements();
    let good = cells[12];
    let mut src = ExpertChunkSource::new(&g, &good, &Style::nominal());
    let ok = evaluate_cell(g, good, 12, 2, 1, &mut src, &GridOptions::default()).unwrap();
    assert_eq!((ok.successes, ok.trials), (2, 2));
    // An expert that aims 2 cm along the pads off fails every trial.
    let mut off = Style::nominal();
    off.grasp_error = [0.0, 0.02];
    let mut src = ExpertChunkSource::new(&g, &good, &off);
    let bad = evaluate_cell(g, good, 12, 2, 1, &mut src, &GridOptions::default()).unwrap();
    assert_eq!((bad.successes, bad.trials), (0, 2));
    let mut all = Vec::new();
    for (i, p) in cells.iter().enumerate() {
        let mut c = if i % 2 == 0 { ok.clone() } else { bad.clone() };
        c.placement = *p;
        all.push(c);
    }
    let r = GridResult {
        cells: all,
        simulated_s: 10.0,
        wall_s: 0.1,
    };
    assert_eq!(r.successes(), 30);
    assert_eq!(r.trials(), 60);
    assert!((r.speed() - 100.0).abs() < 1e-9);
    let table = r.table();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + GRID_ROWS);
    assert!(
        lines[1].contains("2/2") && lines[1].contains("0/2"),
        "{table}"
    );
}
