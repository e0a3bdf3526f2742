//! A written policy package loads and verifies, passes `onnx.checker.check_model(full_check=True)`
//! (Python `onnx` from the project's `.venv`, installed by `tools/setup.sh`), and gives back the
//! same candle model.

use candle_core::{Device, Tensor};
use policy::package::PolicyPackage;
use shm_types::normalization::Normalizer;
use std::path::{Path, PathBuf};
use std::process::Command;
use trainer::dataset::Normalization;
use trainer::export::{load_policy_model, write_policy_package};
use trainer::policy::{PolicyConfig, PolicyModel};

fn tiny() -> PolicyConfig {
    PolicyConfig {
        points_per_frame: 8,
        point_widths: vec![16],
        point_feature_dim: 12,
        proprio_widths: vec![8, 8],
        hidden_dim: 16,
        blocks: 1,
        heads: 2,
        time_embed_dim: 8,
        mlp_ratio: 2,
        ode_steps: 4,
    }
}

fn norm() -> Normalization {
    Normalization {
        action: Normalizer::new([-0.5; 10], [0.5; 10]).unwrap(),
        proprio: Normalizer::new([-0.4; 10], [0.6; 10]).unwrap(),
        point: Normalizer::new([-1.0, -1.0, 0.0], [1.0, 1.0, 0.5]).unwrap(),
    }
}

/// A scratch folder (removed when the guard drops) and a path in it that does not exist yet.
fn scratch(name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::Builder::new()
        .prefix(&format!("flowcorrect-trainer-{name}-"))
        .tempdir()
        .unwrap();
    let path = tmp.path().join(name);
    (tmp, path)
}

fn workspace() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}

#[test]
fn package_round_trip_and_onnx_full_check() {
    let model = PolicyModel::new(&tiny(), 3).unwrap();
    let (_tmp, dir) = scratch("package");
    let mut t = toml::Table::new();
    t.insert("note".into(), "test".into());
    let sha = write_policy_package(&dir, "test-task", &model, &norm(), t).unwrap();

    let pkg = PolicyPackage::load(&dir).unwrap();
    assert_eq!(pkg.sha256, sha);
    assert_eq!(pkg.manifest.dims.cond_tokens, 16);
    assert_eq!(pkg.manifest.dims.cond_dim, 20);
    assert_eq!(pkg.manifest.dims.hidden_dim, 16);
    assert_eq!(
        pkg.manifest.training.get("note").and_then(|v| v.as_str()),
        Some("test")
    );
    assert_eq!(pkg.manifest.normalization, norm().to_stats());

    let (back, nback, _) = load_policy_model(&dir).unwrap();
    assert_eq!(nback, norm());
    for ((n1, v1), (n2, v2)) in model.named_vars().iter().zip(back.named_vars().iter()) {
        assert_eq!(n1, n2);
        let a: Vec<f32> = v1.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = v2.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(a, b, "{n1}");
    }

    // A corrupted weights file is refused with a clear error.
    let w = dir.join("weights.safetensors");
    let mut bytes = std::fs::read(&w).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&w, bytes).unwrap();
    let err = load_policy_model(&dir)
        .err()
        .expect("corrupt weights must be refused")
        .to_string();
    assert!(err.contains("sha256"), "{err}");

    // onnx.checker, full check, on each graph.
    let python = workspace().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run `bash tools/setup.sh` (installs onnx for this test)",
        python.display()
    );
    let out = Command::new(&python)
        .arg(workspace().join("tests/python/check_onnx.py"))
        .args(["encoder.onnx", "trunk.onnx", "head.onnx"].map(|f| dir.join(f)))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "onnx.checker failed:\n{text}");
    assert_eq!(text.matches("ok ").count(), 3, "{text}");
}

#[test]
fn sampling_is_finite_and_shaped() {
    let model = PolicyModel::new(&tiny(), 4).unwrap();
    let dev = Device::Cpu;
    let cond = model
        .encode(
            &Tensor::zeros((2, 2, 8, 3), candle_core::DType::F32, &dev).unwrap(),
            &Tensor::ones((2, 2, 10), candle_core::DType::F32, &dev).unwrap(),
        )
        .unwrap();
    assert_eq!(cond.dims(), &[2, 16, 20]);
    let x0 = Tensor::randn(0f32, 1.0, (2, 14, 10), &dev).unwrap();
    let x = model.sample(&cond, &x0, 4).unwrap();
    assert_eq!(x.dims(), &[2, 14, 10]);
    // A fresh model's head ends in a zero Linear: the velocity is zero and sampling returns x0.
    let a: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f32> = x0.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(a, b);
}
