//! Point-cloud downsampling as the policy expects it: deterministic farthest-point sampling,
//! shared by the serving process, the trainer's dataset and the evaluation.

/// Farthest-point downsampling of `points` to `out.len()` points, deterministic (starts at the
/// first point). Fewer points than wanted are repeated cyclically. `dist` is scratch of at least
/// `points.len()`. Allocates nothing.
pub fn farthest_point_sample(points: &[[f32; 3]], out: &mut [[f32; 3]], dist: &mut [f32]) {
    let n = points.len();
    if n == 0 || out.is_empty() {
        return;
    }
    if n <= out.len() {
        for (i, o) in out.iter_mut().enumerate() {
            *o = points[i % n];
        }
        return;
    }
    let dist = &mut dist[..n];
    dist.fill(f32::INFINITY);
    let mut current = 0usize;
    for o in out.iter_mut() {
        let c = points[current];
        *o = c;
        let (mut best, mut best_d) = (0usize, -1.0f32);
        for (i, (p, d)) in points.iter().zip(dist.iter_mut()).enumerate() {
            let dd = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if dd < *d {
                *d = dd;
            }
            if *d > best_d {
                best_d = *d;
                best = i;
            }
        }
        current = best;
    }
}
