//! The head and gate graphs, run in ONNX Runtime, equal their Rust reference forward passes.

use ort::value::Tensor;
use policy::graphs::{
    GATE_HIDDEN_DIM, GATE_TOKEN_DIM, GateWeights, HeadWeights, gate_graph, head_graph,
};
use policy::onnx_graph::to_bytes;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn random(rng: &mut StdRng, n: usize, s: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-s..s)).collect()
}

#[test]
fn head_graph_matches_reference() {
    let mut rng = StdRng::seed_from_u64(7);
    let (d, a, h, b) = (24, 10, 14, 3);
    let w = HeadWeights {
        d,
        out: a,
        rms_weight: random(&mut rng, d, 1.5),
        w1: random(&mut rng, d * d, 0.4),
        b1: random(&mut rng, d, 0.2),
        w2: random(&mut rng, a * d, 0.4),
        b2: random(&mut rng, a, 0.2),
    };
    w.check().unwrap();
    let mut s = policy::runtime::session_from_memory(&to_bytes(&head_graph(&w, h)), 1).unwrap();
    let x = random(&mut rng, b * h * d, 2.0);
    let out = s
        .run(ort::inputs!["hidden" => Tensor::from_array(([b, h, d], x.clone())).unwrap()])
        .unwrap();
    let (shape, v) = out["velocity"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![b as i64, h as i64, a as i64]);
    for tok in 0..b * h {
        let r = w.forward_token(&x[tok * d..(tok + 1) * d]);
        for o in 0..a {
            assert!(
                (r[o] - v[tok * a + o]).abs() < 1e-4,
                "token {tok} dim {o}: {} vs {}",
                r[o],
                v[tok * a + o]
            );
        }
    }
}

#[test]
fn gate_graph_matches_reference() {
    let mut rng = StdRng::seed_from_u64(8);
    let (c, t, b) = (20, 12, 2);
    let w = GateWeights {
        d_cond: c,
        w1: random(&mut rng, GATE_TOKEN_DIM * c, 0.5),
        b1: random(&mut rng, GATE_TOKEN_DIM, 0.2),
        w2: random(&mut rng, GATE_HIDDEN_DIM * GATE_TOKEN_DIM, 0.5),
        b2: random(&mut rng, GATE_HIDDEN_DIM, 0.2),
        w3: random(&mut rng, GATE_HIDDEN_DIM, 0.5),
        b3: vec![0.1],
    };
    w.check().unwrap();
    let mut s = policy::runtime::session_from_memory(&to_bytes(&gate_graph(&w, t)), 1).unwrap();
    let cond = random(&mut rng, b * t * c, 1.0);
    let out = s
        .run(ort::inputs!["cond" => Tensor::from_array(([b, t, c], cond.clone())).unwrap()])
        .unwrap();
    let (shape, alpha) = out["alpha"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![b as i64, 1]);
    for i in 0..b {
        let r = w.forward(&cond[i * t * c..(i + 1) * t * c]);
        assert!((r - alpha[i]).abs() < 1e-5, "row {i}: {r} vs {}", alpha[i]);
        assert!(alpha[i] > 0.0 && alpha[i] < 1.0);
    }
}
