//! A new run never mixes with the one before: what an earlier run wrote into the output
//! folder is moved aside, and the join takes the inference record the run just wrote.

use demo::stack::set_aside_previous_run;
use demo::story::find_inference_record;
use std::time::Duration;

#[test]
fn an_earlier_run_is_moved_aside_and_other_files_stay() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("demo-output");
    assert_eq!(set_aside_previous_run(&run).unwrap(), None, "absent");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("trainer.toml"), b"epochs = 40").unwrap();
    assert_eq!(
        set_aside_previous_run(&run).unwrap(),
        None,
        "no run's files there"
    );
    std::fs::create_dir_all(run.join("recordings/episodes")).unwrap();
    std::fs::write(run.join("recordings/episodes/01-before-hard.mcap"), b"old").unwrap();
    std::fs::create_dir_all(run.join("report")).unwrap();
    let first = set_aside_previous_run(&run).unwrap().expect("moved");
    assert!(!run.join("recordings").exists() && !run.join("report").exists());
    assert_eq!(
        std::fs::read(run.join("trainer.toml")).unwrap(),
        b"epochs = 40"
    );
    assert_eq!(
        std::fs::read(first.join("recordings/episodes/01-before-hard.mcap")).unwrap(),
        b"old"
    );
    assert!(first.join("report").is_dir());
    // A second run within the same second gets a folder of its own; nothing is overwritten.
    std::fs::create_dir_all(run.join("logs")).unwrap();
    let second = set_aside_previous_run(&run).unwrap().expect("moved");
    assert_ne!(first, second);
    assert!(first.join("recordings").is_dir() && second.join("logs").is_dir());
}

#[test]
fn the_join_takes_the_inference_record_written_last() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // A record of an earlier run under the plain name, this run's beside it (inference never
    // overwrites a record), and another episode's.
    std::fs::write(dir.join("inference-1.mcap"), b"earlier run").unwrap();
    std::thread::sleep(Duration::from_millis(20));
    std::fs::write(
        dir.join("inference-1-1797641184034921327.mcap"),
        b"this run",
    )
    .unwrap();
    std::fs::write(dir.join("inference-12.mcap"), b"episode 12").unwrap();
    let got = find_inference_record(dir, 1).expect("found");
    assert_eq!(std::fs::read(&got).unwrap(), b"this run");
    assert_eq!(
        std::fs::read(find_inference_record(dir, 12).unwrap()).unwrap(),
        b"episode 12"
    );
    assert_eq!(find_inference_record(dir, 2), None);
}
