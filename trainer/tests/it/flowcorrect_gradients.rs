//! The faer backward pass of the head with LoRA (and of the gate) matches central finite
//! differences and candle's autograd to 1e-3 relative, on random heads and LoRA factors.

use candle_core::{D, DType, Device, Tensor, Var};
use faer::Mat;
use policy::graphs::RMS_EPS;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use trainer::flowcorrect::gate::Gate;
use trainer::flowcorrect::head::{backward, forward};
use trainer::flowcorrect::lora::{HeadMats, Lora, LoraGrads};
use trainer::flowcorrect::synthetic::{SyntheticSpec, random_head};

fn rand_mat(rng: &mut StdRng, r: usize, c: usize, s: f64) -> Mat<f64> {
    Mat::from_fn(r, c, |_, _| rng.random_range(-s..s))
}

/// A random head, random non-zero LoRA factors, random tokens and loss weights C
/// (loss = Σ C ⊙ v).
fn case(seed: u64) -> (HeadMats, Lora, Mat<f64>, Mat<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let spec = SyntheticSpec {
        hidden_dim: 16,
        ..SyntheticSpec::default()
    };
    let head = HeadMats::from_weights(&random_head(&spec, &mut rng)).unwrap();
    let (d, a, r) = (16, 10, 3);
    let lora = Lora {
        rank: r,
        scale: 0.7,
        a1: rand_mat(&mut rng, r, d, 0.5),
        b1: rand_mat(&mut rng, d, r, 0.5),
        a2: rand_mat(&mut rng, r, d, 0.5),
        b2: rand_mat(&mut rng, a, r, 0.5),
    };
    let x = rand_mat(&mut rng, 7, d, 2.0);
    let c = rand_mat(&mut rng, 7, a, 1.0);
    (head, lora, x, c)
}

fn loss(head: &HeadMats, lora: &Lora, x: &Mat<f64>, c: &Mat<f64>) -> f64 {
    let (v, _) = forward(head, Some(lora), x);
    let mut s = 0.0;
    for i in 0..v.nrows() {
        for j in 0..v.ncols() {
            s += c[(i, j)] * v[(i, j)];
        }
    }
    s
}

fn faer_grads(head: &HeadMats, lora: &Lora, x: &Mat<f64>, c: &Mat<f64>) -> LoraGrads {
    let (_, cache) = forward(head, Some(lora), x);
    let mut g = LoraGrads::zeros_like(lora);
    backward(head, lora, &cache, c, &mut g);
    g
}

fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-2)
}

#[test]
fn backward_matches_finite_differences() {
    for seed in 0..3 {
        let (head, lora, x, c) = case(seed);
        let g = faer_grads(&head, &lora, &x, &c);
        let eps = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..4 {
            let (rows, cols) = (lora.params()[k].nrows(), lora.params()[k].ncols());
            for i in 0..rows {
                for j in 0..cols {
                    let mut lp = lora.clone();
                    lp.params_mut()[k][(i, j)] += eps;
                    let mut lm = lora.clone();
                    lm.params_mut()[k][(i, j)] -= eps;
                    let fd = (loss(&head, &lp, &x, &c) - loss(&head, &lm, &x, &c)) / (2.0 * eps);
                    let an = g.mats()[k][(i, j)];
                    worst = worst.max(rel_err(fd, an));
                    assert!(
                        rel_err(fd, an) < 1e-3,
                        "seed {seed} factor {k} ({i},{j}): faer {an} vs fd {fd}"
                    );
                }
            }
        }
        assert!(worst < 1e-3);
    }
}

fn to_tensor(m: &Mat<f64>) -> Tensor {
    let v: Vec<f64> = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .map(|(i, j)| m[(i, j)])
        .collect();
    Tensor::from_vec(v, (m.nrows(), m.ncols()), &Device::Cpu).unwrap()
}

fn to_var(m: &Mat<f64>) -> Var {
    Var::from_tensor(&to_tensor(m)).unwrap()
}

fn from_tensor(t: &Tensor) -> Mat<f64> {
    let v: Vec<Vec<f64>> = t.to_vec2().unwrap();
    Mat::from_fn(v.len(), v[0].len(), |i, j| v[i][j])
}

#[test]
fn backward_matches_candle_autograd() {
    for seed in 10..13 {
        let (head, lora, x, c) = case(seed);
        let g = faer_grads(&head, &lora, &x, &c);
        let dev = Device::Cpu;
        let row = |v: &[f64]| Tensor::from_vec(v.to_vec(), (1, v.len()), &dev).unwrap();
        let (a1, b1, a2, b2) = (
            to_var(&lora.a1),
            to_var(&lora.b1),
            to_var(&lora.a2),
            to_var(&lora.b2),
        );
        let xt = to_tensor(&x);
        let s = lora.scale;
        let ms = xt.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        let rms = (ms + RMS_EPS as f64).unwrap().sqrt().unwrap();
        let r = xt
            .broadcast_div(&rms)
            .unwrap()
            .broadcast_mul(&row(&head.gain))
            .unwrap();
        let lin = |inp: &Tensor, w: &Mat<f64>, b: &[f64], la: &Var, lb: &Var| {
            let base = inp
                .matmul(&to_tensor(w).t().unwrap())
                .unwrap()
                .broadcast_add(&row(b))
                .unwrap();
            let low = (inp
                .matmul(&la.as_tensor().t().unwrap())
                .unwrap()
                .matmul(&lb.as_tensor().t().unwrap())
                .unwrap()
                * s)
                .unwrap();
            (base + low).unwrap()
        };
        let h = lin(&r, &head.w1, &head.b1, &a1, &b1).gelu().unwrap();
        let v = lin(&h, &head.w2, &head.b2, &a2, &b2);
        let (v_faer, _) = forward(&head, Some(&lora), &x);
        let v_candle = from_tensor(&v);
        for i in 0..v_faer.nrows() {
            for j in 0..v_faer.ncols() {
                assert!(
                    (v_faer[(i, j)] - v_candle[(i, j)]).abs() < 1e-9,
                    "forward differs at ({i},{j})"
                );
            }
        }
        let l = (v * to_tensor(&c)).unwrap().sum_all().unwrap();
        assert_eq!(l.dtype(), DType::F64);
        let store = l.backward().unwrap();
        for (k, var) in [&a1, &b1, &a2, &b2].iter().enumerate() {
            let cg = from_tensor(store.get(var.as_tensor()).unwrap());
            let fg = g.mats()[k];
            for i in 0..fg.nrows() {
                for j in 0..fg.ncols() {
                    assert!(
                        rel_err(cg[(i, j)], fg[(i, j)]) < 1e-3,
                        "seed {seed} factor {k} ({i},{j}): faer {} vs candle {}",
                        fg[(i, j)],
                        cg[(i, j)]
                    );
                }
            }
        }
    }
}

#[test]
fn base_forward_matches_shared_reference() {
    let mut rng = StdRng::seed_from_u64(5);
    let spec = SyntheticSpec {
        hidden_dim: 24,
        ..SyntheticSpec::default()
    };
    let w = random_head(&spec, &mut rng);
    let head = HeadMats::from_weights(&w).unwrap();
    let x: Vec<f32> = (0..5 * 24).map(|_| rng.random_range(-2.0..2.0)).collect();
    let (v, _) = forward(&head, None, &trainer::flowcorrect::head::tokens(&x, 24));
    for t in 0..5 {
        let r = w.forward_token(&x[t * 24..(t + 1) * 24]);
        for o in 0..10 {
            assert!((r[o] as f64 - v[(t, o)]).abs() < 1e-5, "token {t} dim {o}");
        }
    }
}

#[test]
fn gate_backward_matches_finite_differences() {
    let mut rng = StdRng::seed_from_u64(21);
    let gate = Gate::new(6, &mut rng);
    let conds: Vec<Vec<f32>> = (0..4)
        .map(|_| (0..5 * 6).map(|_| rng.random_range(-1.5f32..1.5)).collect())
        .collect();
    let data: Vec<(&[f32], bool)> = conds
        .iter()
        .enumerate()
        .map(|(i, c)| (c.as_slice(), i % 2 == 0))
        .collect();
    let lambda = 0.3;
    let (_, grads) = gate.loss_and_grads(&data, lambda, true);
    let eps = 1e-6;
    let mut checked = 0;
    for (k, grad) in grads.iter().enumerate().take(6) {
        let (rows, cols) = (gate.params()[k].nrows(), gate.params()[k].ncols());
        for i in 0..rows {
            for j in 0..cols {
                let mut gp = gate.clone();
                gp.params_mut()[k][(i, j)] += eps;
                let mut gm = gate.clone();
                gm.params_mut()[k][(i, j)] -= eps;
                let fd = (gp.loss_and_grads(&data, lambda, true).0
                    - gm.loss_and_grads(&data, lambda, true).0)
                    / (2.0 * eps);
                let an = grad[(i, j)];
                assert!(
                    rel_err(fd, an) < 1e-3,
                    "gate param {k} ({i},{j}): {an} vs fd {fd}"
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, gate.parameter_count());
}

/// The head's GELU (a polynomial `exp`, so its loops vectorise) against the formula on libm's
/// `tanh`: within 1e-15 absolute (relative to |x| beyond 1) over −40 … 40, at the extremes and
/// at 0; its derivative within 1e-15 · max(1, |x|)³ (where `1 − t²` is a rounding residue, the
/// factor `x · (1 + 3K x²)` multiplies it).
#[test]
fn gelu_matches_libm_tanh() {
    use trainer::flowcorrect::head::{gelu, gelu_grad};
    const C: f64 = 0.797_884_560_802_865_4;
    const K: f64 = 0.044715;
    let reference = |x: f64| 0.5 * x * (1.0 + (C * (x + K * x * x * x)).tanh());
    let reference_grad = |x: f64| {
        let t = (C * (x + K * x * x * x)).tanh();
        0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * C * (1.0 + 3.0 * K * x * x)
    };
    let mut rng = StdRng::seed_from_u64(5);
    let xs = (0..=80_000)
        .map(|i| -40.0 + i as f64 * 1e-3)
        .chain((0..10_000).map(|_| rng.random_range(-6.0..6.0)))
        .chain([0.0, -0.0, 1e-300, -1e-12, 1e3, -1e3, 1e30, -1e30]);
    let mut worst = (0.0f64, 0.0f64);
    for x in xs {
        let e = (gelu(x) - reference(x)).abs() / x.abs().max(1.0);
        let eg = (gelu_grad(x) - reference_grad(x)).abs() / x.abs().max(1.0).powi(3);
        assert!(e <= 1e-15, "gelu({x}) = {} vs {}", gelu(x), reference(x));
        assert!(
            eg <= 1e-15,
            "gelu'({x}) = {} vs {}",
            gelu_grad(x),
            reference_grad(x)
        );
        worst = (worst.0.max(e), worst.1.max(eg));
    }
    println!("worst: gelu {:.2e}, gelu' {:.2e}", worst.0, worst.1);
}
