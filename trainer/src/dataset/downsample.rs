//! Farthest-point downsampling of one point-cloud frame to a fixed count M.
//!
//! Deterministic: it starts from the first point, then repeatedly takes the point farthest from
//! those chosen (ties: the lowest index), with the inference process's own function. Frames with fewer than M points
//! repeat their points cyclically; an empty frame gives M points at the origin. The inference
//! side must downsample the same way for the policy to see what it was trained on.

/// Farthest-point sampling of `points` to exactly `m` points (see the module docs): the
/// inference process's own function, so training and serving downsample identically.
pub fn farthest_point_sample(points: &[[f32; 3]], m: usize) -> Vec<[f32; 3]> {
    let mut out = vec![[0.0; 3]; m];
    let mut dist = vec![0.0; points.len()];
    policy::downsample::farthest_point_sample(points, &mut out, &mut dist);
    out
}
