//! Adam over a list of faer matrices.

use faer::Mat;

/// Adam settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
}

impl AdamConfig {
    /// Adam's usual moment decays and epsilon (β1 0.9, β2 0.999, ε 1e-8) at learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam state for parameters of fixed shapes.
#[derive(Clone, Debug)]
pub struct Adam {
    cfg: AdamConfig,
    m: Vec<Mat<f64>>,
    v: Vec<Mat<f64>>,
    t: u32,
}

impl Adam {
    /// State for parameters of the given shapes (rows, cols).
    pub fn new(cfg: AdamConfig, shapes: &[(usize, usize)]) -> Self {
        let z = || {
            shapes
                .iter()
                .map(|&(r, c)| Mat::zeros(r, c))
                .collect::<Vec<_>>()
        };
        Self {
            cfg,
            m: z(),
            v: z(),
            t: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u32 {
        self.t
    }

    /// One update of `params` from `grads` (same order and shapes as at construction).
    pub fn step(&mut self, params: &mut [&mut Mat<f64>], grads: &[&Mat<f64>]) {
        self.t += 1;
        let c = self.cfg;
        let bc1 = 1.0 - c.beta1.powi(self.t as i32);
        let bc2 = 1.0 - c.beta2.powi(self.t as i32);
        for (k, (p, g)) in params.iter_mut().zip(grads).enumerate() {
            let (m, v) = (&mut self.m[k], &mut self.v[k]);
            for j in 0..p.ncols() {
                for i in 0..p.nrows() {
                    let gi = g[(i, j)];
                    m[(i, j)] = c.beta1 * m[(i, j)] + (1.0 - c.beta1) * gi;
                    v[(i, j)] = c.beta2 * v[(i, j)] + (1.0 - c.beta2) * gi * gi;
                    let mh = m[(i, j)] / bc1;
                    let vh = v[(i, j)] / bc2;
                    p[(i, j)] -= c.lr * mh / (vh.sqrt() + c.eps);
                }
            }
        }
    }
}
