//! The report's Markdown summary.

use super::{Phase, ReportFiles, ReportInput, positions, success_of};
use rt_loop::command_stats::CommandStats;
use std::fmt::Write;

fn rate(s: usize, n: usize) -> String {
    match wilson_interval(s, n) {
        None => "–".into(),
        Some((lo, hi)) => format!(
            "{s}/{n} ({:.0} %, 95 % CI {:.0}–{:.0} %)",
            100.0 * s as f64 / n as f64,
            100.0 * lo,
            100.0 * hi
        ),
    }
}

/// The Wilson score interval (95 %) of a success rate of `s` in `n` trials: what a handful of
/// live rollouts says about the rate behind them. `None` for no trials.
pub fn wilson_interval(s: usize, n: usize) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    const Z: f64 = 1.959_963_984_540_054;
    let (n, p) = (n as f64, s as f64 / n as f64);
    let centre = (p + Z * Z / (2.0 * n)) / (1.0 + Z * Z / n);
    let half = Z / (1.0 + Z * Z / n) * (p * (1.0 - p) / n + Z * Z / (4.0 * n * n)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// The summary text.
pub fn markdown(input: &ReportInput, files: &ReportFiles) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "# {}\n",
        if input.title.is_empty() {
            "FlowCorrect demo report"
        } else {
            &input.title
        }
    );
    success_section(&mut m, input);
    episodes_section(&mut m, input);
    control_loop_section(&mut m, input);
    figures_section(&mut m, files);
    if let Some(r) = &input.recordings {
        let _ = writeln!(
            m,
            "\n## Recordings\n\nEpisode files (MCAP, JSON messages with JSON schemas; Foxglove opens them) are in `{}`. `target/release/episode-foxglove <episode.mcap> <out.mcap>` adds the point clouds and paths as Foxglove's own `foxglove.PointCloud` and `foxglove.PosesInFrame` messages for its 3D panel.",
            r.display()
        );
    }
    if !input.timings.is_empty() {
        let _ = writeln!(m, "\n## Wall time\n\n| stage | s |\n|---|---|");
        for (k, v) in &input.timings {
            let _ = writeln!(m, "| {k} | {v:.1} |");
        }
    }
    list_section(&mut m, "What ran", &input.log);
    list_section(&mut m, "Processes", &input.exits);
    m
}

/// "Success before and after": the success rate of each phase at each position.
fn success_section(m: &mut String, input: &ReportInput) {
    let _ = writeln!(m, "## Success before and after\n");
    let _ = writeln!(
        m,
        "| position | before (base policy) | beside the trainer (base policy) | corrected rollouts | after (adapter) |"
    );
    let _ = writeln!(m, "|---|---|---|---|---|");
    for p in positions(input) {
        let (bs, bn) = success_of(input, Phase::Before, &p);
        let (ts, tn) = success_of(input, Phase::Training, &p);
        let (cs, cn) = success_of(input, Phase::Corrected, &p);
        let (as_, an) = success_of(input, Phase::After, &p);
        let _ = writeln!(
            m,
            "| {p} | {} | {} | {} | {} |",
            rate(bs, bn),
            rate(ts, tn),
            rate(cs, cn),
            rate(as_, an)
        );
    }
    let _ = writeln!(
        m,
        "\nA handful of live rollouts is a draw: the intervals (Wilson, 95 %) say how little a few \
         tries pin the rate down. The rate itself is measured on the simulated clock with fixed \
         seeds (`eval-correct`)."
    );
}

/// "Episodes": one table row per episode in story order.
fn episodes_section(m: &mut String, input: &ReportInput) {
    let _ = writeln!(m, "\n## Episodes\n");
    let _ = writeln!(
        m,
        "| # | episode | phase | position | kind | outcome | steps | corrected steps | chunks | gate open | adapter | envelope clamps | largest distance from target |"
    );
    let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (i, e) in input.episodes.iter().enumerate() {
        let ep = &e.episode;
        let open = ep.chunks.iter().filter(|c| c.gate_open).count();
        let (clamps, distance) = match e.control() {
            Some(c) => (
                format!(
                    "{} of {} cycles ({:.1} %)",
                    c.clamped_cycles,
                    c.servo_cycles,
                    100.0 * c.clamped_share()
                ),
                format!("{:.1} mm", c.max_deviation_m * 1e3),
            ),
            None => ("–".to_owned(), "–".to_owned()),
        };
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {:?} | {} | {} | {} | {} | {} | {} | {clamps} | {distance} |",
            i + 1,
            e.name,
            e.phase.name(),
            e.position,
            ep.meta.kind,
            ep.meta
                .outcome
                .map(|o| format!("{o:?}"))
                .unwrap_or_else(|| "–".into()),
            ep.steps.len(),
            e.corrected_steps(),
            ep.chunks.len(),
            open,
            if ep.meta.adapter_id == 0 {
                "none".to_owned()
            } else {
                format!("{:016x}", ep.meta.adapter_id)
            }
        );
    }
}

/// "Control loop": the wake-up latency and deadline misses from rt-loop's telemetry.
fn control_loop_section(m: &mut String, input: &ReportInput) {
    let _ = writeln!(m, "\n## Control loop\n");
    if input.telemetry.is_empty() {
        let _ = writeln!(m, "No telemetry was received from rt-loop.");
        return;
    }
    let mut p99: Vec<f64> = input.telemetry.iter().map(|t| t.wake_p99_us).collect();
    let mut max: Vec<f64> = input.telemetry.iter().map(|t| t.wake_max_us).collect();
    p99.sort_by(f64::total_cmp);
    max.sort_by(f64::total_cmp);
    let misses: u64 = input
        .telemetry
        .iter()
        .map(|t| t.deadline_misses)
        .max()
        .unwrap_or(0);
    let _ = writeln!(
        m,
        "{} telemetry windows. Wake-up latency: median window p99 {:.0} µs, worst window max {:.0} µs. Deadline misses (highest count one rt-loop run reported): {misses}.",
        input.telemetry.len(),
        shm_types::stats::nearest_rank(&p99, 0.5).unwrap_or(f64::NAN),
        max.last().copied().unwrap_or(f64::NAN)
    );
    for line in control_lines(input) {
        let _ = writeln!(m, "\n{line}");
    }
    if !envelope_lines(input).is_empty() {
        let _ = writeln!(m, "\n{DISTANCE_NOTE}");
    }
}

/// What the command's distance from the corrected target is, for a reader of the report.
const DISTANCE_NOTE: &str = "The distance is how far the command lags the policy's target: \
the bundled policy's chunks ask for up to 0.4–1.5 m/s between rows (its demonstrations move at \
up to 0.47 m/s) where the envelope allows 0.25 m/s, so the command falls behind, most in a \
rollout's opening move; and where a new chunk starts centimetres from where the one before had \
the target. Timing aside, the command stays nearer the way the target went: what is left there \
is corners the target turned while the command trailed it, and seams. \
`target/release/episode-table <episode.mcap>` prints the distance step by step \
(column `dev mm`), `--chunks` each seam's jump (column `seam mm`).";

/// The control figures a user should see: rt-loop's whole-run wake-up p99 against
/// `cyclictest` beside it, and the envelope's clamps without and with a correction (also
/// printed at the end of the demo).
pub fn control_lines(input: &ReportInput) -> Vec<String> {
    reference_line(input)
        .into_iter()
        .chain(envelope_lines(input))
        .collect()
}

/// rt-loop's whole-run wake-up p99 against `cyclictest` run beside the story, at the same
/// priority and period under the same load.
fn reference_line(input: &ReportInput) -> Option<String> {
    let mut runs = input.run_wake_p99s();
    runs.sort_by(f64::total_cmp);
    let median = shm_types::stats::nearest_rank(&runs, 0.5)?;
    let worst = *runs.last()?;
    let mine = format!(
        "Wake-up latency p99 over each rt-loop run ({} runs, 5 µs resolution): median {median:.0} µs, worst {worst:.0} µs.",
        runs.len()
    );
    let reference = match &input.cyclictest {
        Some(Ok(c)) => format!(
            " cyclictest beside the story (SCHED_FIFO {}, {} ms period, {} wake-ups): p99 {:.0} µs, max {:.0} µs; rt-loop's median run is {:.2}× and its worst {:.2}× cyclictest's p99.",
            crate::reference_latency::priority(),
            crate::reference_latency::PERIOD_US / 1_000,
            c.samples,
            c.p99_us,
            c.max_us,
            median / c.p99_us.max(1.0),
            worst / c.p99_us.max(1.0)
        ),
        Some(Err(why)) => format!(" cyclictest did not run beside the story: {why}."),
        None => String::new(),
    };
    Some(mine + &reference)
}

/// The envelope's clamps over the rollouts without and with a correction: the share of
/// cycles in which the safety net had to cut the command.
fn envelope_lines(input: &ReportInput) -> Vec<String> {
    let mut sums = [CommandStats::default(); 2];
    let mut within = [(0usize, 0usize); 2];
    let mut after = [0.0f64; 2];
    let mut ways = [WaySum::default(), WaySum::default()];
    for e in &input.episodes {
        if let Some(c) = e.control() {
            let k = usize::from(e.corrected_steps() > 0);
            sums[k].absorb(&c);
            within[k].0 += usize::from(c.max_deviation_m <= PATH_TOLERANCE_M);
            within[k].1 += 1;
            if let Some(rest) = e.control_after(OPENING_NS) {
                after[k] = after[k].max(rest.max_deviation_m);
            }
            if let Some(w) = e.path_following() {
                ways[k].add(&w);
            }
        }
    }
    ["without", "with"]
        .iter()
        .zip(sums.iter().zip(within).zip(after).zip(ways))
        .filter(|(_, (((c, _), _), _))| c.servo_cycles > 0)
        .map(|(name, (((c, (inside, n)), rest), way))| {
            format!(
                "Rollouts {name} a correction: the envelope clamped {} of {} cycles ({:.2} %); the command's largest distance from the corrected target {:.1} mm ({inside} of {n} rollouts within {:.0} mm), {:.1} mm after each rollout's opening move (its first {:.1} s){}.",
                c.clamped_cycles,
                c.servo_cycles,
                100.0 * c.clamped_share(),
                c.max_deviation_m * 1e3,
                PATH_TOLERANCE_M * 1e3,
                rest * 1e3,
                OPENING_NS as f64 * 1e-9,
                way.clause()
            )
        })
        .collect()
}

/// The rollouts' commands against the way their targets went ([`super::path`]).
#[derive(Clone, Debug, Default)]
struct WaySum(Vec<super::path::PathFollowing>);

impl WaySum {
    fn add(&mut self, w: &super::path::PathFollowing) {
        self.0.push(*w);
    }

    /// The clause the envelope line ends with (empty without a figure).
    fn clause(&self) -> String {
        let mut off: Vec<f64> = self.0.iter().map(|w| w.off_path_m).collect();
        if off.is_empty() {
            return String::new();
        }
        off.sort_by(f64::total_cmp);
        let within = off.iter().filter(|&&d| d <= PATH_TOLERANCE_M).count();
        let mut trailing: Vec<f64> = self.0.iter().map(|w| w.trailing_s).collect();
        trailing.sort_by(f64::total_cmp);
        format!(
            "; timing aside, off the way the target went (the nearest point of its last {:.0} s) by {:.1} mm at most, {:.1} mm in the median rollout ({within} of {} within {:.0} mm), trailing it by {:.2} s in the median rollout's median step",
            super::path::LOOKBACK_STEPS as f64 * shm_types::dims::ACTION_PERIOD_NS as f64 * 1e-9,
            off[off.len() - 1] * 1e3,
            off[off.len() / 2] * 1e3,
            off.len(),
            PATH_TOLERANCE_M * 1e3,
            trailing[trailing.len() / 2]
        )
    }
}

/// How far the command may stay from the policy's (corrected) target for a rollout to count
/// as executed as planned, m.
const PATH_TOLERANCE_M: f64 = 0.005;

/// The opening move of a rollout, ns: the bundled policy's first chunk moves at its
/// demonstrations' opening speed, which the envelope does not allow, and the command lags it
/// by 11–18 cm there; the distance after it is reported apart.
const OPENING_NS: u64 = 1_500_000_000;

/// "Figures": each picture drawn, then those that could not be drawn and why.
fn figures_section(m: &mut String, files: &ReportFiles) {
    let _ = writeln!(m, "\n## Figures\n");
    for f in &files.figures {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let _ = writeln!(m, "![{name}]({name})\n");
    }
    for e in &files.figure_errors {
        let _ = writeln!(m, "- not drawn: {e}");
    }
}

/// A section of one bullet per line, left out when there are none.
fn list_section(m: &mut String, title: &str, lines: &[String]) {
    if lines.is_empty() {
        return;
    }
    let _ = writeln!(m, "\n## {title}\n");
    for l in lines {
        let _ = writeln!(m, "- {l}");
    }
}
