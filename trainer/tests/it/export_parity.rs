//! The exported graphs, run in ONNX Runtime, equal the candle forward pass within 1e-4:
//! encoder, trunk, head, and a full N-step Euler sampling, for random weights and inputs.

use candle_core::{Device, Tensor};
use ort::value::Tensor as OrtTensor;
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};
use trainer::export::export_graphs;
use trainer::policy::{PolicyConfig, PolicyModel};

const TOL: f32 = 1e-4;

fn tiny() -> PolicyConfig {
    PolicyConfig {
        points_per_frame: 16,
        point_widths: vec![16, 24],
        point_feature_dim: 20,
        proprio_widths: vec![12, 12],
        hidden_dim: 32,
        blocks: 2,
        heads: 4,
        time_embed_dim: 16,
        mlp_ratio: 2,
        ode_steps: 4,
    }
}

/// Every variable random (adaLN-Zero and the zero-initialised head Linear too, so each path of
/// the graph carries signal).
fn randomised(cfg: &PolicyConfig, seed: u64) -> PolicyModel {
    let model = PolicyModel::new(cfg, seed).unwrap();
    let mut rng = StdRng::seed_from_u64(seed);
    for (name, var) in model.named_vars() {
        let n = var.elem_count();
        let values: Vec<f32> = if name.ends_with("norm.weight") || name.ends_with("rms.weight") {
            (0..n).map(|_| rng.random_range(0.5..1.5)).collect()
        } else {
            let fan = var.dims().last().copied().unwrap_or(1).max(1) as f32;
            let s = 1.5 / fan.sqrt();
            (0..n).map(|_| rng.random_range(-s..s)).collect()
        };
        var.set(&Tensor::from_vec(values, var.shape(), &Device::Cpu).unwrap())
            .unwrap();
    }
    model
}

fn normal(rng: &mut StdRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

fn assert_close(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    let scale = a.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
    assert!(
        scale > 1e-3,
        "{what}: outputs are all near zero, the comparison would prove nothing"
    );
    assert!(
        worst < TOL,
        "{what}: max |onnx − candle| = {worst} (scale {scale})"
    );
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// Batch and graph sizes of the comparison.
#[derive(Clone, Copy)]
struct Dims {
    /// Batch B.
    b: usize,
    /// Frames K.
    k: usize,
    /// Points per frame M.
    m: usize,
    /// Horizon H.
    h: usize,
    /// Action size A.
    a: usize,
    /// Condition tokens T.
    tn: usize,
    /// Condition token size D_c.
    dc: usize,
    /// Trunk width d.
    d: usize,
}

/// `trunk.onnx` at `(x, t, dt, cond)`: the hidden states, checked for shape.
fn ort_trunk(
    trunk: &mut ort::session::Session,
    z: Dims,
    (x, t, dt): (&[f32], &[f32], &[f32]),
    cond: &[f32],
) -> Vec<f32> {
    let out = trunk
        .run(ort::inputs![
            "x" => OrtTensor::from_array(([z.b, z.h, z.a], x.to_vec())).unwrap(),
            "t" => OrtTensor::from_array(([z.b], t.to_vec())).unwrap(),
            "dt" => OrtTensor::from_array(([z.b], dt.to_vec())).unwrap(),
            "cond" => OrtTensor::from_array(([z.b, z.tn, z.dc], cond.to_vec())).unwrap(),
        ])
        .unwrap();
    let (shape, hid) = out["hidden"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![z.b as i64, z.h as i64, z.d as i64]);
    hid.to_vec()
}

/// `head.onnx` on hidden states: the velocities.
fn ort_head(head: &mut ort::session::Session, z: Dims, hidden: Vec<f32>) -> Vec<f32> {
    let out = head
        .run(ort::inputs!["hidden" => OrtTensor::from_array(([z.b, z.h, z.d], hidden)).unwrap()])
        .unwrap();
    out["velocity"]
        .try_extract_tensor::<f32>()
        .unwrap()
        .1
        .to_vec()
}

#[test]
fn onnx_runtime_matches_candle() {
    let cfg = tiny();
    let model = randomised(&cfg, 11);
    let g = export_graphs(&model).unwrap();
    let mut enc = policy::runtime::session_from_memory(&g.encoder, 1).unwrap();
    let mut trunk = policy::runtime::session_from_memory(&g.trunk, 1).unwrap();
    let mut head = policy::runtime::session_from_memory(&g.head, 1).unwrap();

    let mut rng = StdRng::seed_from_u64(5);
    let z = Dims {
        b: 3,
        k: 2,
        m: cfg.points_per_frame,
        h: 14,
        a: 10,
        tn: cfg.cond_tokens(),
        dc: cfg.cond_dim(),
        d: cfg.hidden_dim,
    };
    let (b, k, m, h, a) = (z.b, z.k, z.m, z.h, z.a);
    let points: Vec<f32> = (0..b * k * m * 3)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let proprio: Vec<f32> = (0..b * k * 10)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let dev = Device::Cpu;

    // Encoder.
    let cond_c = model
        .encode(
            &Tensor::from_vec(points.clone(), (b, k, m, 3), &dev).unwrap(),
            &Tensor::from_vec(proprio.clone(), (b, k, 10), &dev).unwrap(),
        )
        .unwrap();
    let out = enc
        .run(ort::inputs![
            "points" => OrtTensor::from_array(([b, k, m, 3], points.clone())).unwrap(),
            "proprio" => OrtTensor::from_array(([b, k, 10], proprio.clone())).unwrap(),
        ])
        .unwrap();
    let (shape, cond_o) = out["cond"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![b as i64, z.tn as i64, z.dc as i64]);
    let cond_o = cond_o.to_vec();
    drop(out);
    assert_close("encoder", &cond_o, &values(&cond_c));

    // Trunk and head at random (x, t, dt).
    let x = normal(&mut rng, b * h * a);
    let t: Vec<f32> = (0..b).map(|_| rng.random_range(0.0..1.0)).collect();
    let dt: Vec<f32> = (0..b).map(|_| rng.random_range(0.0..1.0)).collect();
    let hid_c = model
        .hidden(
            &Tensor::from_vec(x.clone(), (b, h, a), &dev).unwrap(),
            &Tensor::from_vec(t.clone(), b, &dev).unwrap(),
            &Tensor::from_vec(dt.clone(), b, &dev).unwrap(),
            &cond_c,
        )
        .unwrap();
    let hid_o = ort_trunk(&mut trunk, z, (&x, &t, &dt), &cond_o);
    assert_close("trunk", &hid_o, &values(&hid_c));

    let vel_c = model.head.forward(&hid_c).unwrap();
    let vel_o = ort_head(&mut head, z, hid_o);
    assert_close("head", &vel_o, &values(&vel_c));

    // Full N-step sampling: encoder once, then N × (trunk, head) Euler steps.
    let n = cfg.ode_steps;
    let x0 = normal(&mut rng, b * h * a);
    let chunk_c = values(
        &model
            .sample(
                &cond_c,
                &Tensor::from_vec(x0.clone(), (b, h, a), &dev).unwrap(),
                n,
            )
            .unwrap(),
    );
    let mut xo = x0;
    let step = 1.0 / n as f32;
    for i in 0..n {
        let times = (vec![i as f32 * step; b], vec![step; b]);
        let hid = ort_trunk(&mut trunk, z, (&xo, &times.0, &times.1), &cond_o);
        let v = ort_head(&mut head, z, hid);
        xo.iter_mut().zip(v).for_each(|(x, v)| *x += step * v);
    }
    assert_close("4-step sampling", &xo, &chunk_c);
}
