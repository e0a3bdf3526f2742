//! The whole protocol in its `--quick` form (pick-and-place, 3 cells, 2 trials, short
//! training) through the real binaries: `eval-paper` and the trainer it starts per variant.
//! Every draw follows from the seed, so a second run gives the same tables; and a run whose
//! stage files survive takes them instead of running the stages again.

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The trainer binary of the profile this test was built in (target/<profile>/trainer).
fn trainer() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let bin = exe.parent().and_then(Path::parent).unwrap().join("trainer");
    assert!(
        bin.is_file(),
        "{}: build the trainer first (the workspace's test build does: cargo test --workspace)",
        bin.display()
    );
    bin
}

fn eval_paper(out: &Path, trainer: &Path) -> std::process::Output {
    let root = workspace_root();
    let o = Command::new(env!("CARGO_BIN_EXE_eval-paper"))
        .current_dir(&root)
        .args([
            "--quick",
            "--tasks",
            "pick-place",
            "--seed",
            "3",
            "--jobs",
            "2",
        ])
        .arg("--out")
        .arg(out)
        .arg("--trainer")
        .arg(trainer)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "eval-paper failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn run_json(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap()
}

/// The results of a run without its timings (which differ from run to run).
fn results(run: &serde_json::Value) -> serde_json::Value {
    let t = &run["tasks"][0];
    serde_json::json!([t["selection"], t["data"], t["evaluations"]])
}

#[test]
fn the_quick_protocol_runs_every_stage_and_repeats_itself() {
    let tmp = tempfile::tempdir().unwrap();
    let trainer = trainer();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    eval_paper(&a, &trainer);

    let report = std::fs::read_to_string(a.join("report.md")).unwrap();
    for heading in ["## Fig. 5", "## Table II", "## Table III", "## Table IV"] {
        assert!(report.contains(heading), "{heading} missing:\n{report}");
    }
    for f in ["fig5.png", "heat-map.png"] {
        let bytes = std::fs::read(a.join(f)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
    let run = run_json(&a);
    let task = &run["tasks"][0];
    let conditions = task["selection"]["conditions"].as_array().unwrap();
    assert_eq!(conditions.len(), 4, "ID-hard1–3 and OOD-hard");
    assert!(
        conditions[3]["cell"].is_null(),
        "the OOD condition is off the grid"
    );
    // Six policies, each on 3 cells × 2 trials and 2 OOD trials.
    let trials: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(a.join("trials.json")).unwrap()).unwrap();
    assert_eq!(trials.len(), 6 * (3 * 2 + 2));
    let training = task["training"].as_array().unwrap();
    assert_eq!(training.len(), 5);
    for t in training {
        assert!(t["wall_s"].as_f64().unwrap() > 0.0, "{t}");
        assert!(t["peak_rss_mib"].as_f64().unwrap() > 10.0, "{t}");
        assert!(Path::new(t["package"].as_str().unwrap()).is_dir(), "{t}");
    }
    for d in task["data"].as_array().unwrap() {
        assert_eq!(d["corrected"], 2, "{d}");
        let pieces = std::fs::read_dir(a.join("pick-place/episodes"))
            .unwrap()
            .count();
        assert!(pieces >= 8, "{pieces} episode files");
    }

    // The same seed in another folder: the same results.
    eval_paper(&b, &trainer);
    assert_eq!(
        results(&run),
        results(&run_json(&b)),
        "same seed, same tables"
    );

    // A run that finds its stage files takes them; one removed stage is run again alone.
    std::fs::remove_file(a.join("pick-place/eval-rt.json")).unwrap();
    eval_paper(&a, &trainer);
    let again = run_json(&a);
    assert_eq!(results(&run), results(&again));
    let stages = again["tasks"][0]["stages"].as_array().unwrap();
    for s in stages {
        let fresh = s["stage"] == "eval-rt";
        assert_eq!(s["cached"], !fresh, "{s}");
    }
}
