//! The systemd units: what they say, and that `deploy/systemd/` holds exactly what the
//! generator writes.

use std::path::PathBuf;

use rt_check::CpuSet;
use rt_check::units::{UnitOptions, generate};

fn deploy_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/systemd")
}

#[test]
fn committed_units_are_what_the_generator_writes() {
    let files = generate(&UnitOptions::reference()).unwrap();
    let dir = deploy_dir();
    for f in &files {
        let path = dir.join(f.name);
        let committed =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            committed == f.text,
            "{} differs from the generator's; rewrite it with \
             `cargo run -p rt-check -- --units deploy/systemd --cpus 0-3 --cpu 3 --priority 80`",
            path.display()
        );
    }
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut expected: Vec<String> = files.iter().map(|f| f.name.to_owned()).collect();
    expected.sort();
    assert_eq!(
        names, expected,
        "files in deploy/systemd that the generator does not write"
    );
}

fn unit<'a>(files: &'a [rt_check::units::UnitFile], name: &str) -> &'a str {
    &files.iter().find(|f| f.name == name).unwrap().text
}

/// The setting lines of a unit (comments and blank lines left out).
fn settings(text: &str) -> Vec<&str> {
    text.lines()
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect()
}

#[test]
fn rt_loop_unit_has_its_limits_cpu_and_no_restart() {
    let files = generate(&UnitOptions {
        cpus: CpuSet::parse("0-7").unwrap(),
        loop_cpu: 5,
        priority: 70,
    })
    .unwrap();
    let s = settings(unit(&files, "flowcorrect-rt-loop.service"));
    for line in [
        "ExecStart=/usr/local/bin/rt-loop --config /etc/flowcorrect/rt-loop.toml --cpu 5 --priority 70",
        "CPUAffinity=0-4,6-7",
        "LimitRTPRIO=99",
        "LimitMEMLOCK=infinity",
        "Restart=no",
        "PartOf=flowcorrect.target",
    ] {
        assert!(s.contains(&line), "missing {line:?} in {s:#?}");
    }
    // The loop thread sets its own policy: the process as a whole stays normal.
    assert!(
        !s.iter().any(|l| l.starts_with("CPUSchedulingPolicy")),
        "{s:#?}"
    );
    let inf = settings(unit(&files, "flowcorrect-inference.service"));
    assert!(inf.contains(&"CPUAffinity=0-4,6-7"), "{inf:#?}");
    assert!(inf.contains(&"Nice=-5"), "{inf:#?}");
    assert!(
        inf.iter()
            .any(|l| l.starts_with("ExecStart=/usr/local/bin/inference --policy ")),
        "{inf:#?}"
    );
    let target = settings(unit(&files, "flowcorrect.target"));
    assert!(
        target.contains(&"Wants=flowcorrect-inference.service flowcorrect-rt-loop.service"),
        "{target:#?}"
    );
    // Never at boot: no [Install].
    assert!(!target.contains(&"[Install]"), "{target:#?}");
    assert!(unit(&files, "flowcorrect.target").contains("taskset -c 0-4,6-7 nice -n 10 trainer"));
}

#[test]
fn every_setting_line_has_a_known_key() {
    // A typo in a key makes systemd ignore the line with only a log message.
    let known = [
        "Description",
        "PartOf",
        "Wants",
        "After",
        "Type",
        "User",
        "Group",
        "StateDirectory",
        "ExecStart",
        "CPUAffinity",
        "LimitRTPRIO",
        "LimitMEMLOCK",
        "KillSignal",
        "TimeoutStopSec",
        "Restart",
        "Environment",
        "Nice",
    ];
    for f in generate(&UnitOptions::reference()).unwrap() {
        for line in settings(&f.text) {
            if line.starts_with('[') {
                assert!(
                    ["[Unit]", "[Service]"].contains(&line),
                    "{}: {line}",
                    f.name
                );
                continue;
            }
            let key = line.split_once('=').map(|(k, _)| k).unwrap_or(line);
            assert!(known.contains(&key), "{}: unknown key in {line:?}", f.name);
        }
    }
}

#[test]
fn impossible_cpu_layouts_are_refused() {
    let one = UnitOptions {
        cpus: CpuSet::parse("0").unwrap(),
        loop_cpu: 0,
        priority: 80,
    };
    assert!(generate(&one).unwrap_err().contains("no CPU is left"));
    let outside = UnitOptions {
        cpus: CpuSet::parse("0-3").unwrap(),
        loop_cpu: 4,
        priority: 80,
    };
    assert!(generate(&outside).unwrap_err().contains("not among"));
    let prio = UnitOptions {
        priority: 0,
        ..UnitOptions::reference()
    };
    assert!(generate(&prio).is_err());
}
