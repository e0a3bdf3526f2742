//! The frozen trunk as FlowCorrect sees it: `(x_n, t, Δt, cond) → hidden`, batched. The real
//! one is the policy package's `trunk.onnx` run in ONNX Runtime ([`OrtTrunk`]).

use ort::session::Session;
use ort::value::Tensor;

/// A frozen trunk giving hidden states for the head.
pub trait Trunk {
    /// Hidden width d.
    fn hidden_dim(&self) -> usize;
    /// Hidden states `f32[B,H,d]` (row-major) for latents `x f32[B,H,A]`, flow time `t`, step
    /// size `dt` (the same for every row) and condition tokens `cond f32[B,T,D_c]`.
    fn hidden(
        &mut self,
        x: &[f32],
        t: f32,
        dt: f32,
        cond: &[f32],
        batch: usize,
    ) -> anyhow::Result<Vec<f32>>;
}

/// Output `name` of a session run as `f32` values, refused unless its shape is `want` and
/// every value is finite (`what` names the graph in the error).
pub(crate) fn checked_output<'a>(
    out: &'a ort::session::SessionOutputs<'_>,
    name: &str,
    want: &[i64],
    what: &str,
) -> anyhow::Result<&'a [f32]> {
    let (shape, values) = out[name].try_extract_tensor::<f32>()?;
    anyhow::ensure!(
        shape.to_vec() == want,
        "{what} {name} shape {:?}, expected {want:?}",
        shape.to_vec()
    );
    anyhow::ensure!(
        values.iter().all(|v| v.is_finite()),
        "{what} produced NaN or infinity"
    );
    Ok(values)
}

/// The trunk's working memory per call, in condition-token values at the trunk's width
/// (T·d per sample): [`auto_rows`] fits this many into one call.
pub const CALL_TOKEN_VALUES: usize = 1 << 21;

/// Samples per trunk call for a policy of these sizes: as many as keep T·d per call within
/// [`CALL_TOKEN_VALUES`], at least one (512 for the bundled policy, so its batches run whole;
/// 4 for a d = 512 trunk over 2 × 512 points).
pub fn auto_rows(dims: &policy::package::PolicyDims) -> usize {
    (CALL_TOKEN_VALUES / (dims.cond_tokens * dims.hidden_dim).max(1)).max(1)
}

/// `trunk.onnx` (ONNX contract of the design brief §6) in an ONNX Runtime session.
///
/// A batch runs through the graph in slices of at most `max_rows` rows, so the runtime's
/// working memory is set by the slice and not by the number of samples.
pub struct OrtTrunk {
    session: Session,
    max_rows: usize,
    horizon: usize,
    action_dim: usize,
    cond_tokens: usize,
    cond_dim: usize,
    hidden_dim: usize,
}

impl OrtTrunk {
    /// A session over the trunk graph's bytes with `threads` intra-op threads, running at most
    /// `max_rows` rows per call (0 is taken as 1).
    pub fn new(
        onnx: &[u8],
        dims: &policy::package::PolicyDims,
        threads: usize,
        max_rows: usize,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            session: policy::runtime::session_from_memory(onnx, threads)?,
            max_rows: max_rows.max(1),
            horizon: dims.horizon,
            action_dim: dims.action_dim,
            cond_tokens: dims.cond_tokens,
            cond_dim: dims.cond_dim,
            hidden_dim: dims.hidden_dim,
        })
    }
}

impl Trunk for OrtTrunk {
    fn hidden_dim(&self) -> usize {
        self.hidden_dim
    }

    fn hidden(
        &mut self,
        x: &[f32],
        t: f32,
        dt: f32,
        cond: &[f32],
        batch: usize,
    ) -> anyhow::Result<Vec<f32>> {
        let (h, a, tk, c) = (
            self.horizon,
            self.action_dim,
            self.cond_tokens,
            self.cond_dim,
        );
        anyhow::ensure!(
            x.len() == batch * h * a,
            "trunk x: {} values, need {}",
            x.len(),
            batch * h * a
        );
        anyhow::ensure!(
            cond.len() == batch * tk * c,
            "trunk cond: {} values, need {}",
            cond.len(),
            batch * tk * c
        );
        let mut all = Vec::with_capacity(batch * h * self.hidden_dim);
        let mut start = 0;
        while start < batch {
            let n = self.max_rows.min(batch - start);
            let out = self.session.run(ort::inputs![
                "x" => Tensor::from_array(([n, h, a], x[start * h * a..(start + n) * h * a].to_vec()))?,
                "t" => Tensor::from_array(([n], vec![t; n]))?,
                "dt" => Tensor::from_array(([n], vec![dt; n]))?,
                "cond" => Tensor::from_array(([n, tk, c], cond[start * tk * c..(start + n) * tk * c].to_vec()))?,
            ])?;
            let want = [n as i64, h as i64, self.hidden_dim as i64];
            all.extend_from_slice(checked_output(&out, "hidden", &want, "trunk")?);
            start += n;
        }
        Ok(all)
    }
}
