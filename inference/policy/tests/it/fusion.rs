//! The fusion pass: what it fuses in the bundled policy, that the fused runner computes the
//! chunks of the graphs as written, and that near-misses of the patterns are left alone.

use policy::fusion::{FusionCount, fuse};
use policy::onnx_graph::{Dim, GraphBuilder, to_bytes};
use policy::package::PolicyPackage;
use std::path::Path;

fn bundled() -> PolicyPackage {
    PolicyPackage::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/pick-place/base"),
    )
    .unwrap()
}

/// Runs a one-input, one-output model on `x` (shape `[1, n]`).
fn run(bytes: &[u8], x: &[f32]) -> Vec<f32> {
    policy::runtime::init().unwrap();
    let mut s = policy::runtime::session_from_memory(bytes, 1).unwrap();
    let input = ort::value::Tensor::from_array(([1usize, x.len()], x.to_vec())).unwrap();
    let out = s.run(ort::inputs!["x" => input]).unwrap();
    out["y"].try_extract_tensor::<f32>().unwrap().1.to_vec()
}

/// The operator types of a model's nodes, in order.
fn op_types(bytes: &[u8]) -> Vec<String> {
    use onnx_protobuf::Message;
    let m = onnx_protobuf::ModelProto::parse_from_bytes(bytes).unwrap();
    m.graph
        .unwrap()
        .node
        .iter()
        .map(|n| n.op_type.clone())
        .collect()
}

/// `y = gelu(x·W + b)` as the exporter writes it, with the GELU's inner constant (0.044715)
/// set to `k`.
fn gelu_model(k: f32) -> Vec<u8> {
    let mut g = GraphBuilder::new("gelu");
    let x = g.input("x", &[Dim::Fixed(1), Dim::Fixed(4)]);
    let w: Vec<f32> = (0..16).map(|i| (i as f32 - 7.5) / 6.0).collect();
    let h = g.linear("lin", &x, &w, Some(&[0.1, -0.2, 0.3, -0.4]), 4, 4);
    let y = policy::graphs::gelu_tanh_node(&mut g, &h);
    g.output("y", &y, &[Dim::Fixed(1), Dim::Fixed(4)]);
    let mut m = g.finish();
    let graph = m.graph.as_mut().unwrap();
    let inner = graph
        .initializer
        .iter_mut()
        .find(|t| t.name.starts_with("gelu_k"))
        .unwrap();
    inner.float_data = vec![k];
    to_bytes(&m)
}

#[test]
fn the_bundled_policy_fuses_every_gelu_and_attention_and_keeps_its_values() {
    let pkg = bundled();
    let trunk = fuse(&pkg.trunk, "trunk.onnx").unwrap();
    // Two blocks, each a self- and a cross-attention and an MLP; the time embeddings' Mish
    // (softplus, tanh) is not a GELU.
    assert_eq!(
        trunk.count,
        FusionCount {
            gelu: 2,
            attention: 2,
            self_attention: 2,
        }
    );
    assert!(trunk.nodes.1 + 60 < trunk.nodes.0, "{:?}", trunk.nodes);
    let ops = op_types(&trunk.bytes);
    assert_eq!(ops.iter().filter(|o| *o == "Attention").count(), 2);
    assert_eq!(ops.iter().filter(|o| *o == "MultiHeadAttention").count(), 2);
    assert!(!ops.iter().any(|o| o == "Softmax"), "{ops:?}");
    // The cross-attention's keys and values are made in the head layout, so the split puts
    // their bias, reshape and transpose into the condition's part: its outputs are
    // `[batch, heads, tokens, head_dim]`.
    let d = &pkg.manifest.dims;
    let split = policy::trunk_split::split_trunk(&trunk.bytes, d.cond_tokens, d.cond_dim, true)
        .unwrap()
        .unwrap();
    assert!(!split.shapes.is_empty());
    for s in &split.shapes {
        assert_eq!(s.len(), 4, "{:?}", split.shapes);
        assert_eq!(s[1] * s[3], d.hidden_dim, "{:?}", split.shapes);
    }
    assert!(!op_types(&split.step).iter().any(|o| o == "Transpose"));
    let head = fuse(&pkg.head, "head.onnx").unwrap();
    assert_eq!(head.count.gelu, 1);
    // A fused graph fuses no further.
    let again = fuse(&trunk.bytes, "trunk.onnx").unwrap();
    assert_eq!(again.count, FusionCount::default());
    assert_eq!(again.bytes, trunk.bytes);
}

#[test]
fn a_gelu_with_its_bias_fuses_and_a_chain_with_other_constants_does_not() {
    let model = gelu_model(0.044_715);
    let fused = fuse(&model, "gelu").unwrap();
    assert_eq!(fused.count.gelu, 1);
    // MatMul, FastGelu (the bias folded in), the output's Identity.
    assert_eq!(fused.nodes.1, 3, "{:?}", fused.nodes);
    let x = [0.7, -1.3, 2.2, -0.1];
    let (want, got) = (run(&model, &x), run(&fused.bytes, &x));
    for (w, g) in want.iter().zip(&got) {
        assert!((w - g).abs() <= 1e-6, "{want:?} vs {got:?}");
    }
    assert!(
        want.iter().any(|v| v.abs() > 0.1),
        "the probe is not all zero"
    );

    let other = gelu_model(0.05);
    let unfused = fuse(&other, "not a gelu").unwrap();
    assert_eq!(unfused.count, FusionCount::default());
    assert_eq!(unfused.bytes, other);
}

#[test]
fn an_intermediate_read_outside_its_pattern_keeps_the_pattern_as_written() {
    // The GELU's tanh is also a graph output: fusing would lose it.
    let mut g = GraphBuilder::new("gelu_tap");
    let x = g.input("x", &[Dim::Fixed(1), Dim::Fixed(4)]);
    let y = policy::graphs::gelu_tanh_node(&mut g, &x);
    g.output("y", &y, &[Dim::Fixed(1), Dim::Fixed(4)]);
    let mut m = g.finish();
    let graph = m.graph.as_mut().unwrap();
    let tanh = graph
        .node
        .iter()
        .find(|n| n.op_type == "Tanh")
        .unwrap()
        .output[0]
        .clone();
    let mut tap = graph.output[0].clone();
    tap.name.clone_from(&tanh);
    graph.output.push(tap);
    let bytes = to_bytes(&m);
    let fused = fuse(&bytes, "gelu_tap").unwrap();
    assert_eq!(fused.count, FusionCount::default());
}

#[test]
fn bytes_that_are_no_model_are_refused_with_the_graphs_name() {
    let err = fuse(b"not protobuf at all", "head.onnx").unwrap_err();
    assert!(format!("{err:#}").contains("head.onnx"), "{err:#}");
}
