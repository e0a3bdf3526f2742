//! The FlowCorrect-against-retraining benchmark's generated data is data the trainer accepts:
//! every chunk's `a_base` is what the base policy makes of it, so the replay check refuses
//! none, and both methods train on every generated chunk. The figures a child process prints
//! read back as they were written.

use bench::fc_rt::{GenerateOptions, Method, MethodFigures, MethodOptions, generate, run_method};

#[test]
fn generated_corrections_pass_the_replay_check_and_train_both_methods() {
    policy::runtime::init().expect("ONNX Runtime");
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, base) = generate(
        &GenerateOptions {
            cases: 2,
            corrections: 3,
            anchors: 2,
            config: None,
        },
        dir.path(),
    )
    .expect("generate");

    let mut replayer = trainer::replay::Replayer::new(&base, &[], 1).expect("replayer");
    let report = trainer::replay::replay_folder(&mut replayer, &data, 1e-5).expect("replay");
    assert_eq!(report.checked, 2 * (3 + 2), "{report:?}");
    assert!(report.violations.is_empty(), "{report:?}");
    assert!(report.unchecked.is_empty(), "{report:?}");

    let opts = MethodOptions {
        fc_epochs: 2,
        gate_epochs: 2,
        rt_epochs: 1,
        threads: 1,
        trunk_batch: 0,
    };
    let fc = run_method(&data, &base, &opts, Method::Fc).expect("FlowCorrect");
    // Every corrected chunk's executed rows are corrections, every anchor chunk's anchors.
    assert_eq!(fc.method, Method::Fc);
    assert!(fc.corrections > 0 && fc.anchors > 0, "{fc:?}");
    let rt = run_method(&data, &base, &opts, Method::Rt).expect("retrain");
    assert_eq!((rt.corrections, rt.anchors), (fc.corrections, fc.anchors));
    assert!(fc.params < rt.params, "{fc:?} {rt:?}");

    let json = serde_json::to_string(&fc).expect("to JSON");
    let back: MethodFigures = serde_json::from_str(&json).expect("from JSON");
    assert_eq!(back, fc);
}
