//! The frozen trunk as FlowCorrect sees it: `(x_n, t, Δt, cond) → hidden`, batched. The real
//! one is the policy package's `trunk.onnx` run in ONNX Runtime ([`OrtTrunk`]), split as the
//! inference runner splits it (`policy::trunk_split`): the condition's part (its projection,
//! every block's keys and values) is computed once per sample and kept, found again by the
//! sample's condition tokens, and gathered into the step graph's inputs for each call.

use ort::session::Session;
use ort::value::TensorRef;
use policy::runner::GraphForm;
use std::collections::HashMap;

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
    graph: TrunkGraph,
    max_rows: usize,
    horizon: usize,
    action_dim: usize,
    cond_tokens: usize,
    cond_dim: usize,
    hidden_dim: usize,
}

/// Most context values kept (256 MiB of f32); past it the kept contexts are dropped and made
/// again as samples come.
pub const CONTEXT_STORE_VALUES: usize = 1 << 26;

/// The trunk's sessions: the whole graph, or its two parts with the contexts kept.
enum TrunkGraph {
    Whole(Session),
    Split(Box<SplitSessions>),
}

/// The split trunk's sessions and every sample's context made so far.
struct SplitSessions {
    context: Session,
    step: Session,
    /// Each context output's shape at batch 1 (the first entry is the batch).
    shapes: Vec<Vec<usize>>,
    /// Each context output's values per sample.
    per_sample: Vec<usize>,
    /// Condition tokens of every kept sample, in slot order.
    conds: Vec<f32>,
    /// Per context output, every kept sample's values in slot order.
    store: Vec<Vec<f32>>,
    /// Slots by a hash of the condition tokens.
    slots: HashMap<u64, Vec<usize>>,
    /// Per context output, the current slice's samples gathered.
    gathered: Vec<Vec<f32>>,
    /// The condition buffer of the last call and its samples' slots, which the slices of a
    /// call gather from (the N Euler steps of an epoch pass the same buffer).
    last: Option<(Vec<f32>, Vec<usize>)>,
}

/// FNV-1a over the bits of `values`.
fn hash_values(values: &[f32]) -> u64 {
    values.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

impl SplitSessions {
    fn new(s: policy::trunk_split::SplitTrunk, threads: usize) -> anyhow::Result<Self> {
        let per_sample: Vec<usize> = s.shapes.iter().map(|v| v[1..].iter().product()).collect();
        Ok(Self {
            context: policy::runtime::session_from_memory(&s.context, threads)?,
            step: policy::runtime::session_from_memory(&s.step, threads)?,
            gathered: vec![Vec::new(); per_sample.len()],
            store: vec![Vec::new(); per_sample.len()],
            per_sample,
            shapes: s.shapes,
            conds: Vec::new(),
            slots: HashMap::new(),
            last: None,
        })
    }

    /// The slot of the sample whose condition tokens are `cond`, if kept.
    fn slot_of(&self, cond: &[f32]) -> Option<usize> {
        let n = cond.len();
        self.slots
            .get(&hash_values(cond))?
            .iter()
            .copied()
            .find(|&i| &self.conds[i * n..(i + 1) * n] == cond)
    }

    /// Finds every sample's slot (`batch` samples of `tk × c` condition tokens in `cond`) for
    /// the slices that follow, making the context of those not kept yet, `max_rows` at a time;
    /// nothing to do when `cond` is the last call's buffer again.
    fn prepare(
        &mut self,
        cond: &[f32],
        batch: usize,
        max_rows: usize,
        (tk, c): (usize, usize),
    ) -> anyhow::Result<()> {
        if self
            .last
            .as_ref()
            .is_some_and(|(last, _)| last.as_slice() == cond)
        {
            return Ok(());
        }
        self.last = None;
        let per = tk * c;
        let sample = |i: usize| &cond[i * per..(i + 1) * per];
        let mut missing = self.missing(cond, batch, per);
        let kept: usize = self.store.iter().map(Vec::len).sum();
        let adding: usize = missing.len() * self.per_sample.iter().sum::<usize>();
        if kept + adding > CONTEXT_STORE_VALUES {
            self.conds.clear();
            self.store.iter_mut().for_each(Vec::clear);
            self.slots.clear();
            missing = self.missing(cond, batch, per);
        }
        for part in missing.chunks(max_rows) {
            let n = part.len();
            let gathered: Vec<f32> = part
                .iter()
                .flat_map(|&i| sample(i).iter().copied())
                .collect();
            let out = self.context.run(
                ort::inputs!["cond" => TensorRef::from_array_view(([n, tk, c], &*gathered))?],
            )?;
            for (k, store) in self.store.iter_mut().enumerate() {
                let mut want: Vec<i64> = self.shapes[k].iter().map(|&d| d as i64).collect();
                want[0] = n as i64;
                let name = policy::trunk_split::CONTEXT_NAMES[k];
                store.extend_from_slice(checked_output(&out, name, &want, "trunk context")?);
            }
            for &i in part {
                let slot = self.conds.len() / per;
                self.conds.extend_from_slice(sample(i));
                self.slots
                    .entry(hash_values(sample(i)))
                    .or_default()
                    .push(slot);
            }
        }
        let slots: Vec<usize> = (0..batch)
            .map(|i| {
                self.slot_of(sample(i))
                    .expect("every sample's context was just made")
            })
            .collect();
        self.last = Some((cond.to_vec(), slots));
        Ok(())
    }

    /// The kept contexts of the prepared batch's samples `start..start + n`, in order, into
    /// `gathered`.
    fn gather(&mut self, start: usize, n: usize) {
        let slots = match &self.last {
            Some((_, slots)) => &slots[start..start + n],
            None => &[],
        };
        for ((g, store), &per) in self
            .gathered
            .iter_mut()
            .zip(&self.store)
            .zip(&self.per_sample)
        {
            g.clear();
            for &slot in slots {
                g.extend_from_slice(&store[slot * per..(slot + 1) * per]);
            }
        }
    }

    /// The samples of `cond` whose context is not kept, each distinct one once.
    fn missing(&self, cond: &[f32], batch: usize, per: usize) -> Vec<usize> {
        let sample = |i: usize| &cond[i * per..(i + 1) * per];
        let mut seen: HashMap<u64, Vec<usize>> = HashMap::new();
        let mut missing = Vec::new();
        for i in 0..batch {
            if self.slot_of(sample(i)).is_some() {
                continue;
            }
            let twins = seen.entry(hash_values(sample(i))).or_default();
            if twins.iter().all(|&j| sample(j) != sample(i)) {
                twins.push(i);
                missing.push(i);
            }
        }
        missing
    }
}

impl OrtTrunk {
    /// A session over the trunk graph's bytes with `threads` intra-op threads, running at most
    /// `max_rows` rows per call (0 is taken as 1), split where the condition ends (see the
    /// module's documentation) when the graph has a part of the condition's own.
    pub fn new(
        onnx: &[u8],
        dims: &policy::package::PolicyDims,
        threads: usize,
        max_rows: usize,
    ) -> anyhow::Result<Self> {
        Self::with_form(onnx, dims, threads, max_rows, GraphForm::FAST)
    }

    /// As [`OrtTrunk::new`], the graph in `form` (that of the policy runner, so the hidden
    /// states the adapter learns on are those inference computes); with
    /// [`GraphForm::AS_PACKAGED`] the whole trunk as written runs at every call (the baseline
    /// the fast form is checked against).
    pub fn with_form(
        onnx: &[u8],
        dims: &policy::package::PolicyDims,
        threads: usize,
        max_rows: usize,
        form: GraphForm,
    ) -> anyhow::Result<Self> {
        let formed = form.graph(onnx, "trunk.onnx")?;
        let onnx = formed.as_slice();
        let split = if form.split {
            policy::trunk_split::split_trunk(onnx, dims.cond_tokens, dims.cond_dim, false)?
        } else {
            None
        };
        let graph = match split {
            Some(s) => TrunkGraph::Split(Box::new(SplitSessions::new(s, threads)?)),
            None => TrunkGraph::Whole(policy::runtime::session_from_memory(onnx, threads)?),
        };
        Ok(Self {
            graph,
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
        if let TrunkGraph::Split(split) = &mut self.graph {
            split.prepare(cond, batch, self.max_rows, (tk, c))?;
        }
        let mut all = Vec::with_capacity(batch * h * self.hidden_dim);
        let mut start = 0;
        while start < batch {
            let n = self.max_rows.min(batch - start);
            let xs = &x[start * h * a..(start + n) * h * a];
            let (tv, dtv) = (vec![t; n], vec![dt; n]);
            let mut inputs = ort::inputs![
                "x" => TensorRef::from_array_view(([n, h, a], xs))?,
                "t" => TensorRef::from_array_view(([n], &*tv))?,
                "dt" => TensorRef::from_array_view(([n], &*dtv))?,
            ];
            let out = match &mut self.graph {
                TrunkGraph::Split(split) => {
                    split.gather(start, n);
                    for (k, g) in split.gathered.iter().enumerate() {
                        let mut shape = split.shapes[k].clone();
                        shape[0] = n;
                        inputs.push((
                            policy::trunk_split::CONTEXT_NAMES[k].into(),
                            TensorRef::from_array_view((shape, &g[..]))?.into(),
                        ));
                    }
                    split.step.run(inputs)?
                }
                TrunkGraph::Whole(session) => {
                    let cs = &cond[start * tk * c..(start + n) * tk * c];
                    inputs.push((
                        "cond".into(),
                        TensorRef::from_array_view(([n, tk, c], cs))?.into(),
                    ));
                    session.run(inputs)?
                }
            };
            let want = [n as i64, h as i64, self.hidden_dim as i64];
            all.extend_from_slice(checked_output(&out, "hidden", &want, "trunk")?);
            start += n;
        }
        Ok(all)
    }
}
