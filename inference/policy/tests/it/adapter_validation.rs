//! Adapter packages are validated before they may serve: a good one loads, and each kind of
//! corruption is refused with a message naming what is wrong.

use onnx_protobuf::Message as _;
use policy::PolicyRunner;
use policy::adapter_check::{DEFAULT_MAX_PROBE_VELOCITY, load_adapter};
use policy::fixture::{FixtureSize, adapter_parts, safetensors_bytes, write_policy};
use policy::package::PolicyPackage;
use std::path::{Path, PathBuf};

const SIZE: FixtureSize = FixtureSize {
    points_per_frame: 32,
    cond_dim: 32,
    hidden_dim: 48,
    trunk_blocks: 1,
};

/// A fresh folder, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-inference-adapters-{name}-"))
        .tempdir()
        .unwrap()
}

fn check(
    dir: &Path,
    pkg: &PolicyPackage,
    probe: &mut PolicyRunner,
) -> Result<policy::Adapter, String> {
    load_adapter(dir, pkg, probe, 1, DEFAULT_MAX_PROBE_VELOCITY).map_err(|e| format!("{e:#}"))
}

#[test]
fn good_adapter_loads_and_every_corruption_is_refused() {
    let tmp = temp("all");
    let root = tmp.path();
    let fx = write_policy(&root.join("policy"), 5, SIZE).unwrap();
    let pkg = PolicyPackage::load(&root.join("policy")).unwrap();
    let mut probe = PolicyRunner::new(&pkg, 1).unwrap();
    let good = adapter_parts(&fx, 9, 3, 0.0);

    let ok_dir = root.join("good");
    let sha = good.write(&ok_dir).unwrap();
    let a = check(&ok_dir, &pkg, &mut probe).expect("a good adapter loads");
    assert_eq!((a.version, a.sha256.as_str()), (3, sha.as_str()));
    assert!(
        probe.adapter().is_none(),
        "the probe's adapter slot is left empty"
    );

    let mut cases: Vec<(&str, PathBuf, &str)> = Vec::new();

    let mut p = good.clone();
    p.head_onnx.truncate(p.head_onnx.len() / 3);
    let d = root.join("truncated");
    p.write(&d).unwrap();
    cases.push(("truncated head.onnx", d, "head.onnx"));

    let mut p = good.clone();
    let other = write_policy(
        &root.join("other-policy"),
        6,
        FixtureSize {
            cond_dim: 24,
            ..SIZE
        },
    )
    .unwrap();
    p.gate_onnx = adapter_parts(&other, 9, 3, 0.0).gate_onnx;
    let d = root.join("wrong-shapes");
    p.write(&d).unwrap();
    cases.push(("gate for another condition size", d, "gate.onnx"));

    // A head with one operator more than the project's (here an Expand of its output to a
    // shape of 2^40 elements, which would exhaust memory in the probe run).
    let mut p = good.clone();
    let mut m = onnx_protobuf::ModelProto::parse_from_bytes(&p.head_onnx).unwrap();
    let g = m.graph.as_mut().unwrap();
    let out = g.output[0].name.clone();
    let mut shape = onnx_protobuf::TensorProto::new();
    shape.name = "huge_shape".into();
    shape.data_type = onnx_protobuf::tensor_proto::DataType::INT64 as i32;
    shape.dims = vec![2];
    shape.int64_data = vec![1 << 20, 1 << 20];
    g.initializer.push(shape);
    for n in g.node.iter_mut() {
        for o in n.output.iter_mut().filter(|o| **o == out) {
            *o = "before_expand".into();
        }
    }
    let mut expand = onnx_protobuf::NodeProto::new();
    expand.op_type = "Expand".into();
    expand.input = vec!["before_expand".into(), "huge_shape".into()];
    expand.output = vec![out];
    g.node.push(expand);
    p.head_onnx = onnx_protobuf::Message::write_to_bytes(&m).unwrap();
    let d = root.join("extra-operator");
    p.write(&d).unwrap();
    cases.push((
        "a head with an extra Expand",
        d,
        "not the graph this project builds",
    ));

    let mut p = good.clone();
    p.head.w1[17] = f32::NAN;
    p.rebuild_graphs(fx.dims.cond_tokens);
    let d = root.join("nan-head");
    p.write(&d).unwrap();
    cases.push(("NaN in the merged head", d, "NaN"));

    let mut p = good.clone();
    p.lora_safetensors =
        safetensors_bytes(&[("head.linear1.lora_a", vec![2], &[1.0, f32::INFINITY])]);
    let d = root.join("nan-lora");
    p.write(&d).unwrap();
    cases.push(("infinite LoRA factor", d, "lora.safetensors"));

    let d = root.join("hash-mismatch");
    good.write(&d).unwrap();
    let mut bytes = std::fs::read(d.join("gate.onnx")).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    std::fs::write(d.join("gate.onnx"), bytes).unwrap();
    cases.push((
        "file changed after writing",
        d,
        "does not match the manifest",
    ));

    let mut p = good.clone();
    p.base_policy_sha256 = "0".repeat(64);
    let d = root.join("wrong-base");
    p.write(&d).unwrap();
    cases.push(("made for another policy", d, "wrong base policy"));

    let mut p = good.clone();
    p.head.b2.iter_mut().for_each(|b| *b = 1.0e4);
    p.rebuild_graphs(fx.dims.cond_tokens);
    let d = root.join("fast");
    p.write(&d).unwrap();
    cases.push(("velocities beyond the bound", d, "exceeds the bound"));

    let d = root.join("missing");
    cases.push(("no package at all", d, "adapter.toml"));

    for (what, dir, needle) in cases {
        match check(&dir, &pkg, &mut probe) {
            Ok(_) => panic!("{what}: accepted"),
            Err(e) => assert!(
                e.contains(needle),
                "{what}: message {e:?} should mention {needle:?}"
            ),
        }
        assert!(probe.adapter().is_none());
    }
}
