//! The in-process runner: the N-step ODE equals its parts composed by hand, the head in ONNX
//! Runtime equals the reference forward pass, a closed gate gives the base policy's output
//! bit for bit, and graphs that break the contract are refused.

use policy::adapter_check::{probe_observation, probe_x0};
use policy::fixture::{FixtureSize, PolicyFixture, adapter_parts, write_policy};
use policy::package::{AdapterPackage, PolicyPackage};
use policy::{Adapter, ChunkMatrix, GateMode, GraphForm, PolicyRunner, Sample};
use shm_types::dims::{ACTION_DIM, H_PRED};
use std::path::Path;

/// A fresh folder, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("fc-inference-runner-{name}-"))
        .tempdir()
        .unwrap()
}

const SIZE: FixtureSize = FixtureSize {
    points_per_frame: 32,
    cond_dim: 32,
    hidden_dim: 48,
    trunk_blocks: 1,
};

fn policy(name: &str) -> (tempfile::TempDir, PolicyFixture, PolicyPackage) {
    let dir = temp(name);
    let fx = write_policy(&dir.path().join("policy"), 7, SIZE).unwrap();
    let pkg = PolicyPackage::load(&dir.path().join("policy")).unwrap();
    (dir, fx, pkg)
}

fn adapter(dir: &Path, fx: &PolicyFixture, pkg: &PolicyPackage, gate_bias: f32) -> Adapter {
    let path = dir.join(format!("adapter-{gate_bias}"));
    adapter_parts(fx, 11, 1, gate_bias).write(&path).unwrap();
    Adapter::new(&AdapterPackage::load(&path).unwrap(), &pkg.manifest.dims, 1).unwrap()
}

/// The ODE by hand from the runner's parts, with the base or the adapter head.
fn manual(
    r: &mut PolicyRunner,
    pkg: &PolicyPackage,
    x0: &ChunkMatrix,
    adapted: bool,
) -> ChunkMatrix {
    let cond = r.encode(&probe_observation(pkg)).unwrap().to_vec();
    let n = r.ode_steps();
    let dt = 1.0 / n as f32;
    let mut x = *x0;
    for step in 0..n {
        let hidden = r.trunk(&x, step as f32 * dt, dt, &cond).unwrap().to_vec();
        let v = if adapted {
            r.adapter_head(&hidden).unwrap().unwrap().to_vec()
        } else {
            r.head(&hidden).unwrap().to_vec()
        };
        for (i, row) in x.iter_mut().enumerate() {
            for (j, xv) in row.iter_mut().enumerate() {
                *xv += dt * v[i * ACTION_DIM + j];
            }
        }
    }
    x
}

#[test]
fn sample_equals_the_ode_composed_by_hand_and_head_matches_reference() {
    let (_dir, fx, pkg) = policy("compose");
    let mut r = PolicyRunner::new(&pkg, 1).unwrap();
    let x0 = probe_x0();
    let mut s = Sample::default();
    r.sample(&probe_observation(&pkg), &x0, &mut s).unwrap();
    assert_eq!(s.x_final, manual(&mut r, &pkg, &x0, false));
    assert_eq!((s.alpha, s.gate_open, s.adapter_id), (0.0, false, 0));
    assert!(s.x_final != x0, "the ODE moved x");
    for (a, x) in s.actions.iter().zip(s.x_final.iter()) {
        assert_eq!(*a, r.action_normalizer().denormalize(x));
    }

    // Head in ONNX Runtime vs the reference forward pass on the trunk's real hidden states.
    let cond = r.encode(&probe_observation(&pkg)).unwrap().to_vec();
    let hidden = r.trunk(&x0, 0.25, 0.25, &cond).unwrap().to_vec();
    let v = r.head(&hidden).unwrap().to_vec();
    let d = fx.dims.hidden_dim;
    for h in 0..H_PRED {
        let want = fx.head.forward_token(&hidden[h * d..(h + 1) * d]);
        for (j, w) in want.iter().enumerate() {
            let got = v[h * ACTION_DIM + j];
            assert!((got - w).abs() < 1e-4, "token {h} dim {j}: {got} vs {w}");
        }
    }
}

#[test]
fn a_guided_sample_ends_on_its_pinned_rows_and_an_empty_guide_changes_nothing() {
    use policy::seam_guide::SeamGuide;
    let (_dir, _fx, pkg) = policy("guide");
    let mut r = PolicyRunner::new(&pkg, 1).unwrap();
    let obs = probe_observation(&pkg);
    let x0 = probe_x0();
    let mut free = Sample::default();
    r.sample(&obs, &x0, &mut free).unwrap();
    let mut none = Sample::default();
    r.sample_guided(&obs, &x0, GateMode::Auto, Some(&SeamGuide::NONE), &mut none)
        .unwrap();
    assert_eq!(none, free, "a guide with no weight is no guide");

    let mut g = SeamGuide::NONE;
    for (k, row) in g.rows.iter_mut().enumerate().take(3) {
        row.fill(0.1 * k as f32 - 0.3);
    }
    g.weights[..3].fill(1.0);
    g.weights[3] = 0.5;
    g.rows[3].fill(0.7);
    let mut guided = Sample::default();
    r.sample_guided(&obs, &x0, GateMode::Auto, Some(&g), &mut guided)
        .unwrap();
    for k in 0..3 {
        assert_eq!(guided.x_final[k], g.rows[k], "row {k} ends on its guide");
    }
    // A half-pinned row moves towards its guide; an unpinned row ends where the trunk takes it.
    let towards = |k: usize| {
        (0..ACTION_DIM)
            .map(|j| {
                (guided.x_final[k][j] - g.rows[k][j]).abs()
                    - (free.x_final[k][j] - g.rows[k][j]).abs()
            })
            .sum::<f32>()
    };
    assert!(
        towards(3) < 0.0,
        "row 3 is closer to its guide than sampled freely"
    );

    // A guide out of range is refused, not sampled.
    g.weights[0] = 2.0;
    let err = r
        .sample_guided(&obs, &x0, GateMode::Auto, Some(&g), &mut guided)
        .unwrap_err();
    assert!(format!("{err:#}").contains("weight 0"), "{err:#}");
}

#[test]
fn closed_gate_gives_the_base_policy_exactly_and_open_gate_the_merged_head() {
    let (tmp, fx, pkg) = policy("gate");
    let dir = tmp.path();
    let obs = probe_observation(&pkg);
    let x0 = probe_x0();
    let mut base = PolicyRunner::new(&pkg, 1).unwrap();
    let mut sb = Sample::default();
    base.sample(&obs, &x0, &mut sb).unwrap();

    let mut gated = PolicyRunner::new(&pkg, 1).unwrap();
    let closed = adapter(dir, &fx, &pkg, -40.0);
    let closed_id = closed.id;
    gated.swap_adapter(Some(closed));
    let mut sc = Sample::default();
    gated.sample(&obs, &x0, &mut sc).unwrap();
    assert!(sc.alpha < 0.5 && !sc.gate_open, "α = {}", sc.alpha);
    assert_eq!(sc.adapter_id, closed_id);
    assert_eq!(
        sc.x_final, sb.x_final,
        "closed gate must reproduce the base policy bit for bit"
    );
    assert_eq!(sc.actions, sb.actions);

    // The same adapter forced open changes the output (so the equality above is not vacuous)
    // and equals the ODE with the merged head composed by hand.
    let mut so = Sample::default();
    gated
        .sample_with(&obs, &x0, GateMode::ForceOpen, &mut so)
        .unwrap();
    assert!(so.gate_open);
    assert_ne!(so.x_final, sb.x_final);
    assert_eq!(so.x_final, manual(&mut gated, &pkg, &x0, true));

    // An adapter whose gate opens on its own.
    gated.swap_adapter(Some(adapter(dir, &fx, &pkg, 40.0)));
    let mut sa = Sample::default();
    gated.sample(&obs, &x0, &mut sa).unwrap();
    assert!(sa.alpha > 0.5 && sa.gate_open, "α = {}", sa.alpha);
    assert_eq!(sa.x_final, manual(&mut gated, &pkg, &x0, true));
}

#[test]
fn graphs_that_break_the_contract_are_refused() {
    let (tmp, _fx, _pkg) = policy("contract");
    let dir = tmp.path();
    // A policy whose trunk is 40 wide but whose manifest says 48.
    let other = write_policy(
        &dir.join("narrow"),
        3,
        FixtureSize {
            hidden_dim: 40,
            ..SIZE
        },
    )
    .unwrap();
    assert_eq!(other.dims.hidden_dim, 40);
    let mut narrow = PolicyPackage::load(&dir.join("narrow")).unwrap();
    narrow.manifest.dims.hidden_dim = 48;
    let e = PolicyRunner::new(&narrow, 1)
        .err()
        .expect("shape mismatch must be refused")
        .to_string();
    assert!(e.contains("trunk.onnx") && e.contains("hidden"), "{e}");
    // Truncated encoder bytes.
    let mut broken = PolicyPackage::load(&dir.join("narrow")).unwrap();
    broken.encoder.truncate(broken.encoder.len() / 2);
    let e = PolicyRunner::new(&broken, 1)
        .err()
        .expect("truncated model must be refused")
        .to_string();
    assert!(e.contains("encoder.onnx"), "{e}");
}

#[test]
fn the_bundled_policy_package_verifies_and_samples() {
    // The package the demo ships with: hashes checked on load, shapes against the manifest,
    // and one chunk from the probe observation lands inside the demonstrations' action range.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/pick-place/base");
    let pkg = PolicyPackage::load(&dir).unwrap();
    assert_eq!(pkg.manifest.name, "pick-place");
    let mut runner = PolicyRunner::new(&pkg, 1).unwrap();
    let obs = probe_observation(&pkg);
    let mut s = Sample::default();
    runner
        .sample_with(&obs, &probe_x0(), GateMode::Auto, &mut s)
        .unwrap();
    let n = &pkg.manifest.normalization;
    for a in &s.actions {
        for (i, (v, (lo, hi))) in a
            .iter()
            .zip(n.action_min.iter().zip(&n.action_max))
            .take(3)
            .enumerate()
        {
            let span = hi - lo;
            assert!(
                *v > lo - span && *v < hi + span,
                "position {i}: {v} outside [{lo}, {hi}] by more than its span"
            );
        }
    }
}

#[test]
fn the_split_and_fused_trunk_reproduces_the_whole_trunk() {
    // The runner computes the condition's part of the trunk once per chunk, and GELU and
    // attention as fused operators; the chunk must be the one the graphs as written give at
    // every step, for a fixture and for the bundled policy (whose condition part is the token
    // projection and each block's keys and values). The split alone is bit for bit.
    let (_dir, _fx, fixture) = policy("split");
    let bundled = PolicyPackage::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/pick-place/base"),
    )
    .unwrap();
    for (what, pkg, values) in [("fixture", &fixture, None), ("bundled", &bundled, Some(4))] {
        let d = pkg.manifest.dims;
        let split = policy::trunk_split::split_trunk(&pkg.trunk, d.cond_tokens, d.cond_dim, true)
            .unwrap()
            .expect("the condition has a part of its own");
        if let Some(n) = values {
            assert_eq!(split.shapes.len(), n, "{what}: {:?}", split.shapes);
        }
        assert!(split.shapes.iter().all(|s| s[0] == 1), "{what}");
        if values.is_some() {
            // The time embeddings and each block's modulation depend on t and dt alone.
            let time = split.time.as_ref().expect("a part of t and dt alone");
            assert!(!time.shapes.is_empty() && time.shapes.iter().all(|s| s[0] == 1));
        }
        let split_only = GraphForm {
            split: true,
            fuse: false,
        };
        for (form, bound) in [(split_only, 0.0), (GraphForm::FAST, 1e-5)] {
            let mut a = PolicyRunner::with_form(pkg, 1, form).unwrap();
            let mut b = PolicyRunner::with_form(pkg, 1, GraphForm::AS_PACKAGED).unwrap();
            let obs = probe_observation(pkg);
            let (mut sa, mut sb) = (Sample::default(), Sample::default());
            let mut worst = 0.0f32;
            for k in 0..5 {
                let mut x0 = probe_x0();
                x0.iter_mut()
                    .flatten()
                    .enumerate()
                    .for_each(|(i, v)| *v = ((i * 7 + k * 13) % 17) as f32 / 8.5 - 1.0);
                a.sample_with(&obs, &x0, GateMode::Auto, &mut sa).unwrap();
                b.sample_with(&obs, &x0, GateMode::Auto, &mut sb).unwrap();
                for (ra, rb) in sa.x_final.iter().zip(&sb.x_final) {
                    for (va, vb) in ra.iter().zip(rb) {
                        worst = worst.max((va - vb).abs());
                    }
                }
            }
            // Another N (the time part's outputs prepared again) and a flow time no chunk
            // of this N uses (computed on the spot).
            a.set_ode_steps(3).unwrap();
            b.set_ode_steps(3).unwrap();
            let x0 = probe_x0();
            a.sample_with(&obs, &x0, GateMode::Auto, &mut sa).unwrap();
            b.sample_with(&obs, &x0, GateMode::Auto, &mut sb).unwrap();
            let cond = b.encode(&obs).unwrap().to_vec();
            let ha = a.trunk(&x0, 0.3, 0.7, &cond).unwrap().to_vec();
            let hb = b.trunk(&x0, 0.3, 0.7, &cond).unwrap();
            let rows = sa.x_final.iter().flatten().zip(sb.x_final.iter().flatten());
            for (va, vb) in rows.chain(ha.iter().zip(hb)) {
                worst = worst.max((va - vb).abs());
            }
            assert!(
                worst <= bound,
                "{what}, {form:?}: differs from the graphs as written by {worst} (bound {bound})"
            );
        }
    }
}
