//! The trunk runs a batch in slices of at most `max_rows` samples; the hidden states must not
//! depend on how the batch was sliced (beyond rounding), and a bad batch is still refused whole.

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
