//! The known-answer case: a random head and a synthetic ONNX trunk. Stage 1 drives the ODE
//! end points of the corrected samples to the corrected actions and leaves the anchors' where
//! they were; the gate opens only where corrections were; the exported package's merged head
//! equals base + LoRA, and with the gate closed the package reproduces the base policy.

use ort::value::Tensor;
use policy::onnx_graph::to_bytes;
use policy::package::AdapterPackage;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::flowcorrect::export::{AdapterContents, lora_from_safetensors, write_adapter};
use trainer::flowcorrect::flow_edit::{BatchGuide, EditSample, integrate};
use trainer::flowcorrect::head::{forward, tokens};
use trainer::flowcorrect::lora::HeadMats;
use trainer::flowcorrect::synthetic::{SyntheticCase, SyntheticSpec};
use trainer::flowcorrect::train::{AdapterTrainingConfig, TrainedAdapter, train_adapter};
use trainer::flowcorrect::trunk::{OrtTrunk, Trunk};

struct Fixture {
    case: SyntheticCase,
    head: HeadMats,
    train: Vec<EditSample>,
    held_out: Vec<EditSample>,
    adapter: TrainedAdapter,
    trunk: OrtTrunk,
}

fn end_points(trunk: &mut OrtTrunk, f: &Fixture, s: &EditSample, adapted: bool) -> Vec<f32> {
    let lora = adapted.then_some(&f.adapter.lora);
    integrate(
        trunk as &mut dyn Trunk,
        &f.head,
        lora,
        &s.x0,
        &s.cond,
        1,
        f.case.spec.ode_steps,
        &BatchGuide::none(),
    )
    .unwrap()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// `trainer correct`'s defaults for this case with `epochs` stage 1 epochs, at the stage 1
/// rate (3e-3) and anchor weight (1) the known answer was tuned with.
fn known_answer_training(case: &SyntheticCase, epochs: usize) -> AdapterTrainingConfig {
    let mut cfg = FlowCorrectConfig::default().training(case.spec.ode_steps, 1, 1);
    cfg.flow_edit.epochs = epochs;
    cfg.flow_edit.adam.lr = 3e-3;
    cfg.flow_edit.anchor_weight = 1.0;
    cfg
}

fn fixture() -> Fixture {
    let case = SyntheticCase::new(SyntheticSpec::default()).unwrap();
    let head = HeadMats::from_weights(&case.head).unwrap();
    let train = case.samples(10, 5, 11).unwrap();
    let held_out = case.samples(5, 5, 12).unwrap();
    let mut trunk = case.trunk(3).unwrap();
    let cfg = known_answer_training(&case, 300);
    let adapter = train_adapter(
        &mut trunk,
        &head,
        case.spec.cond_dim,
        &train,
        &[],
        &cfg,
        None,
        &mut |_, _, _| {},
    )
    .unwrap();
    Fixture {
        case,
        head,
        train,
        held_out,
        adapter,
        trunk,
    }
}

#[test]
fn flow_edit_gate_and_package() {
    let mut f = fixture();
    let mut trunk = f.case.trunk(3).unwrap();
    let losses = f.adapter.flow_edit.epoch_loss.clone();
    assert!(
        losses.last().unwrap() < &(losses[0] * 0.05),
        "stage 1 loss {} → {}",
        losses[0],
        losses.last().unwrap()
    );
    check_end_points(&mut trunk, &f);
    check_gate(&f);

    // Export; the merged head in ONNX Runtime equals base + LoRA in faer.
    let tmp = tempfile::Builder::new()
        .prefix("fc-synthetic-")
        .tempdir()
        .unwrap();
    let pkg = export(&f, &tmp.path().join("adapter"));
    check_merged_head(&mut f, &pkg);
    check_package_ode(&mut trunk, &mut f, &pkg);
    check_continued_training(&mut f, &pkg, losses[0]);
}

/// Corrected samples end at a_corr; anchors stay at their base end points.
fn check_end_points(trunk: &mut OrtTrunk, f: &Fixture) {
    let delta = f.case.delta.iter().map(|d| d.abs()).fold(0.0, f32::max);
    for s in &f.train {
        let adapted = end_points(trunk, f, s, true);
        let err = max_abs_diff(&adapted, &s.target);
        if s.anchor {
            assert!(err < 0.02, "anchor end point moved by {err}");
        } else {
            let base = end_points(trunk, f, s, false);
            assert!(
                max_abs_diff(&base, &s.target) > 0.9 * delta,
                "the base must miss the correction"
            );
            assert!(
                err < 0.05,
                "corrected end point {err} from a_corr (δ = {delta})"
            );
        }
    }
}

/// The gate opens on corrected windows only, training and held-out alike.
fn check_gate(f: &Fixture) {
    let report = f.adapter.gate_report.as_ref().unwrap();
    assert_eq!(report.train_accuracy, 1.0);
    for s in f.train.iter().chain(&f.held_out) {
        let alpha = f.adapter.gate.alpha(&s.cond);
        assert_eq!(
            alpha > 0.5,
            !s.anchor,
            "α = {alpha} for a {} sample",
            if s.anchor { "anchor" } else { "corrected" }
        );
        assert!(!(0.2..0.8).contains(&alpha), "α = {alpha} is ambiguous");
    }
}

/// Writes the trained adapter as a package at `dir` and loads it back.
fn export(f: &Fixture, dir: &std::path::Path) -> AdapterPackage {
    let spec = f.case.spec;
    let contents = AdapterContents {
        base_policy_sha256: "00",
        version: 1,
        head: &f.head,
        lora: &f.adapter.lora,
        gate: &f.adapter.gate,
        horizon: spec.horizon,
        cond_tokens: spec.cond_tokens,
        gate_threshold: 0.5,
        training: toml::Table::new(),
        signer: None,
    };
    let sha = write_adapter(dir, &contents).unwrap();
    let pkg = AdapterPackage::load(dir).unwrap();
    assert_eq!(pkg.sha256, sha);
    pkg
}

/// The package's merged head in ONNX Runtime gives the velocities of base + LoRA in faer.
fn check_merged_head(f: &mut Fixture, pkg: &AdapterPackage) {
    let spec = f.case.spec;
    let mut merged = policy::runtime::session_from_memory(&pkg.head, 1).unwrap();
    let (h, a, d) = (spec.horizon, spec.action_dim, spec.hidden_dim);
    for s in f.train.iter().chain(&f.held_out) {
        let hidden = f.trunk.hidden(&s.x0, 0.25, 0.25, &s.cond, 1).unwrap();
        let out = merged
            .run(ort::inputs!["hidden" => Tensor::from_array(([1, h, d], hidden.clone())).unwrap()])
            .unwrap();
        let (_, v) = out["velocity"].try_extract_tensor::<f32>().unwrap();
        let (vf, _) = forward(&f.head, Some(&f.adapter.lora), &tokens(&hidden, d));
        for k in 0..h * a {
            assert!(
                (v[k] as f64 - vf[(k / a, k % a)]).abs() < 1e-5,
                "merged head differs at {k}: {} vs {}",
                v[k],
                vf[(k / a, k % a)]
            );
        }
    }
}

/// The N-step ODE from `s.x0` with `head` (an ONNX Runtime session of a head graph) over
/// `trunk`; returns the end point.
fn ode_with_head(
    trunk: &mut OrtTrunk,
    head: &mut ort::session::Session,
    spec: &SyntheticSpec,
    s: &EditSample,
) -> Vec<f32> {
    let (h, d) = (spec.horizon, spec.hidden_dim);
    let mut x = s.x0.clone();
    let n = spec.ode_steps;
    for step in 0..n {
        let hidden = trunk
            .hidden(&x, step as f32 / n as f32, 1.0 / n as f32, &s.cond, 1)
            .unwrap();
        let out = head
            .run(ort::inputs!["hidden" => Tensor::from_array(([1, h, d], hidden)).unwrap()])
            .unwrap();
        let v = out["velocity"]
            .try_extract_tensor::<f32>()
            .unwrap()
            .1
            .to_vec();
        x.iter_mut().zip(&v).for_each(|(x, v)| *x += v / n as f32);
    }
    x
}

/// The package's gate decides the head; closed, the package's ODE is the base policy's, bit
/// for bit, and open, held-out corrected samples end at a_corr.
fn check_package_ode(trunk: &mut OrtTrunk, f: &mut Fixture, pkg: &AdapterPackage) {
    let spec = f.case.spec;
    let base_graph = to_bytes(&policy::graphs::head_graph(&f.case.head, spec.horizon));
    let mut merged = policy::runtime::session_from_memory(&pkg.head, 1).unwrap();
    let mut base_head = policy::runtime::session_from_memory(&base_graph, 1).unwrap();
    let mut gate = policy::runtime::session_from_memory(&pkg.gate, 1).unwrap();
    let (tk, c) = (spec.cond_tokens, spec.cond_dim);
    for s in &f.held_out {
        let out = gate
            .run(ort::inputs!["cond" => Tensor::from_array(([1, tk, c], s.cond.clone())).unwrap()])
            .unwrap();
        let open =
            out["alpha"].try_extract_tensor::<f32>().unwrap().1[0] > pkg.manifest.gate_threshold;
        let head = if open { &mut merged } else { &mut base_head };
        let end = ode_with_head(trunk, head, &spec, s);
        assert_eq!(open, !s.anchor);
        if s.anchor {
            let mut bh = policy::runtime::session_from_memory(&base_graph, 1).unwrap();
            let base = ode_with_head(&mut f.trunk, &mut bh, &spec, s);
            assert_eq!(
                end, base,
                "gate closed: the package must reproduce the base policy exactly"
            );
        } else {
            assert!(
                max_abs_diff(&end, &s.target) < 0.05,
                "held-out corrected sample ends {} from a_corr",
                max_abs_diff(&end, &s.target)
            );
        }
    }
}

/// Continued training starts from the exported factors, near the trained adapter's loss
/// (`fresh_loss` is the first epoch's loss of the fresh run).
fn check_continued_training(f: &mut Fixture, pkg: &AdapterPackage, fresh_loss: f64) {
    let spec = f.case.spec;
    let (lora, g) = lora_from_safetensors(&pkg.lora).unwrap();
    assert!(max_abs(&lora.b2, &f.adapter.lora.b2) < 1e-6);
    assert!((g.alpha(&f.train[0].cond) - f.adapter.gate.alpha(&f.train[0].cond)).abs() < 1e-4);
    let more = f.case.samples(3, 2, 13).unwrap();
    let cfg = known_answer_training(&f.case, 5);
    let cont = train_adapter(
        &mut f.trunk,
        &f.head,
        spec.cond_dim,
        &more,
        &[],
        &cfg,
        Some((lora, g)),
        &mut |_, _, _| {},
    )
    .unwrap();
    let first = cont.flow_edit.epoch_loss[0];
    assert!(
        first < fresh_loss * 0.2,
        "continued training starts near the trained adapter (loss {first} vs fresh {fresh_loss})"
    );
}

fn max_abs(a: &faer::Mat<f64>, b: &faer::Mat<f64>) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}
