//! Proves the ONNX Runtime set-up: a graph built in Rust runs in the dynamically loaded library
//! and gives the numbers computed here by hand.

use ort::value::Tensor;
use policy::onnx_graph::{Dim, GraphBuilder, to_bytes};

#[test]
fn small_graph_round_trip() {
    policy::runtime::init().unwrap_or_else(|e| panic!("{e}"));
    // y = relu(x · Wᵀ + b), W 2×3.
    let w = [1.0f32, -2.0, 0.5, 0.0, 1.0, -1.0];
    let b = [0.25f32, -0.5];
    let mut g = GraphBuilder::new("round_trip");
    let x = g.input("x", &[Dim::Named("B"), Dim::Fixed(3)]);
    let l = g.linear("lin", &x, &w, Some(&b), 3, 2);
    let y = g.op("Relu", &[&l], &[]);
    g.output("y", &y, &[Dim::Named("B"), Dim::Fixed(2)]);
    let bytes = to_bytes(&g.finish());

    let mut session = policy::runtime::session_from_memory(&bytes, 1).unwrap();
    let xs = vec![1.0f32, 2.0, 3.0, -1.0, 0.5, 2.0];
    let input = Tensor::from_array(([2usize, 3], xs.clone())).unwrap();
    let out = session.run(ort::inputs!["x" => input]).unwrap();
    let (shape, ys) = out["y"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![2, 2]);
    for r in 0..2 {
        for o in 0..2 {
            let mut v = b[o];
            for i in 0..3 {
                v += xs[r * 3 + i] * w[o * 3 + i];
            }
            let expect = v.max(0.0);
            assert!(
                (ys[r * 2 + o] - expect).abs() < 1e-6,
                "row {r} out {o}: {} vs {expect}",
                ys[r * 2 + o]
            );
        }
    }
}

#[test]
fn missing_library_error_names_the_fix() {
    let e = policy::runtime::RuntimeError::NotFound.to_string();
    assert!(
        e.contains("tools/setup.sh") && e.contains("ORT_DYLIB_PATH"),
        "{e}"
    );
}
