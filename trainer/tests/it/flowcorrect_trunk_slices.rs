//! The trunk runs a batch in slices of at most `max_rows` samples; the hidden states must not
//! depend on how the batch was sliced (beyond rounding), and a bad batch is still refused whole.

use policy::runner::GraphForm;
use trainer::flowcorrect::synthetic::{SyntheticCase, SyntheticSpec};
use trainer::flowcorrect::trunk::Trunk;

#[test]
fn sliced_batches_give_the_same_hidden_states() {
    let case = SyntheticCase::new(SyntheticSpec::default()).unwrap();
    let samples = case.samples(4, 3, 5).unwrap();
    let batch = samples.len();
    let x: Vec<f32> = samples.iter().flat_map(|s| s.x0.clone()).collect();
    let cond: Vec<f32> = samples.iter().flat_map(|s| s.cond.clone()).collect();
    let whole = case
        .trunk(batch)
        .unwrap()
        .hidden(&x, 0.3, 0.1, &cond, batch)
        .unwrap();
    let d = case.spec.hidden_dim;
    assert_eq!(whole.len(), batch * case.spec.horizon * d);
    // Every sample's rows must differ from the next one's, so a shifted slice would show.
    let row = case.spec.horizon * d;
    assert!(whole[..row] != whole[row..2 * row]);
    for rows in [1, 2, 3, batch + 4] {
        let sliced = case
            .trunk(rows)
            .unwrap()
            .hidden(&x, 0.3, 0.1, &cond, batch)
            .unwrap();
        assert_eq!(sliced.len(), whole.len());
        // The runtime's kernels may round differently for another batch size (last bits only).
        let worst = sliced
            .iter()
            .zip(&whole)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "slices of {rows} rows differ by {worst}");
    }
}

#[test]
fn a_short_batch_is_refused_before_any_slice_runs() {
    let case = SyntheticCase::new(SyntheticSpec::default()).unwrap();
    let samples = case.samples(2, 1, 5).unwrap();
    let x: Vec<f32> = samples.iter().flat_map(|s| s.x0.clone()).collect();
    let cond: Vec<f32> = samples.iter().flat_map(|s| s.cond.clone()).collect();
    let err = case
        .trunk(1)
        .unwrap()
        .hidden(&x, 0.3, 0.1, &cond[..cond.len() - 1], 3)
        .unwrap_err();
    assert!(err.to_string().contains("trunk cond"), "{err}");
}

#[test]
fn automatic_rows_follow_the_policy_size() {
    use trainer::flowcorrect::trunk::auto_rows;
    let mut dims = SyntheticSpec::default().dims();
    // The bundled policy: 2 × 32 condition tokens, d = 64.
    dims.cond_tokens = 64;
    dims.hidden_dim = 64;
    assert_eq!(auto_rows(&dims), 512);
    // A d = 512 trunk over 2 × 512 points: four samples per call.
    dims.cond_tokens = 1024;
    dims.hidden_dim = 512;
    assert_eq!(auto_rows(&dims), 4);
    // Larger still: one per call, never zero.
    dims.hidden_dim = 4096;
    assert_eq!(auto_rows(&dims), 1);
    dims.cond_tokens = 0;
    assert!(auto_rows(&dims) >= 1);
}

#[test]
fn the_split_trunk_with_kept_contexts_gives_the_whole_trunks_hidden_states() {
    // The bundled policy's trunk, fused and split as the runner runs it: each sample's keys
    // and values made once and found again by its condition tokens, whatever the order of the
    // batch, a sample twice in one batch, or slices of a few rows; against the trunk as
    // written (the fused operators move the last float digits only).
    use trainer::flowcorrect::trunk::OrtTrunk;
    policy::runtime::init().unwrap();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/pick-place/base");
    let pkg = policy::package::PolicyPackage::load(&dir).unwrap();
    let d = pkg.manifest.dims;
    let (h, a, per) = (d.horizon, d.action_dim, d.cond_tokens * d.cond_dim);
    let batch = 6;
    let value = |i: usize, k: usize| ((i * 31 + k * 7) % 23) as f32 / 11.5 - 1.0;
    let x: Vec<f32> = (0..batch * h * a).map(|i| value(i, 1)).collect();
    let mut cond: Vec<f32> = (0..batch * per).map(|i| value(i, 3) * 0.5).collect();
    // Sample 5 is sample 1 again.
    cond.copy_within(per..2 * per, 5 * per);
    let mut whole = OrtTrunk::with_form(&pkg.trunk, &d, 1, 512, GraphForm::AS_PACKAGED).unwrap();
    for rows in [512, 2] {
        let mut split = OrtTrunk::new(&pkg.trunk, &d, 1, rows).unwrap();
        for (round, order) in [[0, 1, 2, 3, 4, 5], [5, 3, 1, 0, 4, 2], [2, 2, 4, 0, 1, 3]]
            .iter()
            .enumerate()
        {
            let xo: Vec<f32> = order
                .iter()
                .flat_map(|&i| x[i * h * a..(i + 1) * h * a].iter().copied())
                .collect();
            let co: Vec<f32> = order
                .iter()
                .flat_map(|&i| cond[i * per..(i + 1) * per].iter().copied())
                .collect();
            let t = 0.25 * round as f32;
            let want = whole.hidden(&xo, t, 0.25, &co, batch).unwrap();
            let got = split.hidden(&xo, t, 0.25, &co, batch).unwrap();
            let worst = got
                .iter()
                .zip(&want)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f32::max);
            assert!(
                worst < 1e-5,
                "rows {rows}, order {order:?}: split and whole differ by {worst}"
            );
        }
    }
}
