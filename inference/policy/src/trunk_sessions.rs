//! The trunk as the policy runner runs it, in the form ([`GraphForm`]) it was asked for: the
//! package's graph as written, or fused ([`crate::fusion`]) and split ([`crate::trunk_split`])
//! into the condition's part (once per chunk), the time part (once per step index, kept while
//! N stays) and the step graph (every Euler step).

use crate::bound_session::{BoundSession, Port};
use crate::package::PolicyDims;
use anyhow::Context;
use shm_types::dims::MAX_ODE_STEPS;

/// How the runner runs the package's graphs: as written, or fused ([`crate::fusion`]) and with
/// the trunk split ([`crate::trunk_split`]). Both are the same functions; the forms differ in
/// speed and in the last float digits (the split alone is bit for bit the whole trunk).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GraphForm {
    /// The condition's part of the trunk once per chunk.
    pub split: bool,
    /// GELU and attention as ONNX Runtime's fused operators (trunk and heads).
    pub fuse: bool,
}

impl GraphForm {
    /// What the runner uses: fused and split.
    pub const FAST: Self = Self {
        split: true,
        fuse: true,
    };
    /// The package's graphs as they are, the whole trunk at every step: the baseline.
    pub const AS_PACKAGED: Self = Self {
        split: false,
        fuse: false,
    };

    /// `bytes` fused when this form fuses, else as they are.
    pub fn graph(self, bytes: &[u8], what: &str) -> anyhow::Result<Vec<u8>> {
        if self.fuse {
            Ok(crate::fusion::fuse(bytes, what)?.bytes)
        } else {
            Ok(bytes.to_vec())
        }
    }
}

/// The trunk as the runner runs it: split ([`crate::trunk_split`]), its context run once per
/// chunk and its step graph at every Euler step, or whole where nothing splits off. One per
/// runner, built once: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub enum TrunkSessions {
    /// `trunk.onnx` itself; input 3 is the condition.
    Whole(BoundSession),
    /// The context (`cond` → `ctx…`), the step graph (`x`, `t`, `dt`, `ctx…`, `tm…` →
    /// `hidden`) and the time part, if any.
    Split {
        context: BoundSession,
        step: BoundSession,
        time: Option<TimeSessions>,
    },
}

/// The trunk's part that depends on `t` and `dt` alone (`t`, `dt` → `tm…`), and its outputs
/// for the N pairs `(t, dt)` a chunk's steps use, computed when N is set.
pub struct TimeSessions {
    session: BoundSession,
    /// Index of `tm0` among the step graph's inputs.
    first: usize,
    /// `(t, dt)` and the part's outputs there, one entry per step of the current N.
    at: Vec<(f32, f32, Vec<Vec<f32>>)>,
}

impl TimeSessions {
    /// Computes the outputs for the `(t, dt)` of each of `n` steps, as
    /// [`PolicyRunner::sample_with`] forms them.
    fn prepare(&mut self, n: usize) -> anyhow::Result<()> {
        self.at.clear();
        let dt = 1.0 / n as f32;
        for step in 0..n {
            let t = step as f32 * dt;
            self.run(t, dt)?;
            let out = (0..self.session.output_count())
                .map(|k| self.session.output(k).to_vec())
                .collect();
            self.at.push((t, dt, out));
        }
        Ok(())
    }

    fn run(&mut self, t: f32, dt: f32) -> anyhow::Result<()> {
        self.session.input_mut(0)[0] = t;
        self.session.input_mut(1)[0] = dt;
        self.session.run()
    }

    /// Puts the part's outputs for `(t, dt)` into the step graph's inputs: the prepared ones
    /// for a step of the current N (no run), else computed now.
    fn bind(&mut self, step: &mut BoundSession, t: f32, dt: f32) -> anyhow::Result<()> {
        let key = (t.to_bits(), dt.to_bits());
        if let Some((_, _, out)) = self
            .at
            .iter()
            .find(|(ti, di, _)| (ti.to_bits(), di.to_bits()) == key)
        {
            for (k, v) in out.iter().enumerate() {
                step.input_mut(self.first + k).copy_from_slice(v);
            }
            return Ok(());
        }
        self.run(t, dt)?;
        for k in 0..self.session.output_count() {
            step.input_mut(self.first + k)
                .copy_from_slice(self.session.output(k));
        }
        Ok(())
    }
}

impl TrunkSessions {
    pub fn new(
        bytes: &[u8],
        d: &PolicyDims,
        threads: usize,
        form: GraphForm,
    ) -> anyhow::Result<Self> {
        let fused = form.graph(bytes, "trunk.onnx")?;
        let bytes = fused.as_slice();
        let state = [
            Port::new("x", &[1, d.horizon, d.action_dim]),
            Port::new("t", &[1]),
            Port::new("dt", &[1]),
        ];
        let cond = Port::new("cond", &[1, d.cond_tokens, d.cond_dim]);
        let hidden = [Port::new("hidden", &[1, d.horizon, d.hidden_dim])];
        let split = if form.split {
            crate::trunk_split::split_trunk(bytes, d.cond_tokens, d.cond_dim, true)
                .context("trunk.onnx: splitting off the condition's part")?
        } else {
            None
        };
        let Some(split) = split else {
            let mut inputs = state.to_vec();
            inputs.push(cond);
            return Ok(Self::Whole(BoundSession::new(
                "trunk.onnx",
                bytes,
                threads,
                &inputs,
                &hidden,
            )?));
        };
        let ctx = ports(&split.shapes, crate::trunk_split::CONTEXT_NAMES);
        let context = BoundSession::new(
            "trunk.onnx (its condition part)",
            &split.context,
            threads,
            &[cond],
            &ctx,
        )?;
        let mut inputs = state.to_vec();
        inputs.extend(ctx);
        let first = inputs.len();
        let time = match &split.time {
            Some(part) => {
                let tm = ports(&part.shapes, crate::trunk_split::TIME_NAMES);
                let session = BoundSession::new(
                    "trunk.onnx (its time part)",
                    &part.graph,
                    threads,
                    &state[1..],
                    &tm,
                )?;
                inputs.extend(tm);
                Some(TimeSessions {
                    session,
                    first,
                    at: Vec::with_capacity(MAX_ODE_STEPS),
                })
            }
            None => None,
        };
        let step = BoundSession::new(
            "trunk.onnx (its step part)",
            &split.step,
            threads,
            &inputs,
            &hidden,
        )?;
        Ok(Self::Split {
            context,
            step,
            time,
        })
    }

    /// Prepares the time part's outputs for chunks of `n` steps.
    pub fn set_ode_steps(&mut self, n: usize) -> anyhow::Result<()> {
        if let Self::Split {
            time: Some(time), ..
        } = self
        {
            time.prepare(n)?;
        }
        Ok(())
    }

    /// Sets the step graph's `t` and `dt` (and the time part's outputs for them).
    pub fn set_time(&mut self, t: f32, dt: f32) -> anyhow::Result<()> {
        let (step, time) = match self {
            Self::Whole(s) => (s, None),
            Self::Split { step, time, .. } => (step, time.as_mut()),
        };
        step.input_mut(1)[0] = t;
        step.input_mut(2)[0] = dt;
        if let Some(time) = time {
            time.bind(step, t, dt)?;
        }
        Ok(())
    }

    /// Takes the condition tokens for the steps that follow (split: runs the context once).
    pub fn set_cond(&mut self, cond: &[f32]) -> anyhow::Result<()> {
        match self {
            Self::Whole(s) => s.input_mut(3).copy_from_slice(cond),
            Self::Split { context, step, .. } => {
                context.input_mut(0).copy_from_slice(cond);
                context.run()?;
                for k in 0..context.output_count() {
                    step.input_mut(3 + k).copy_from_slice(context.output(k));
                }
            }
        }
        Ok(())
    }

    /// The session run at every step (inputs 0–2 are `x`, `t`, `dt`; output 0 `hidden`).
    pub fn step(&mut self) -> &mut BoundSession {
        match self {
            Self::Whole(s) => s,
            Self::Split { step, .. } => step,
        }
    }
}

/// One port per split-off output: its name from `names`, its shape from `shapes`.
fn ports(shapes: &[Vec<usize>], names: [&'static str; 32]) -> Vec<Port> {
    shapes
        .iter()
        .zip(names)
        .map(|(s, name)| Port::new(name, s))
        .collect()
}
