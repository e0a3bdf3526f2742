//! The exporter's tanh GELU, matched value by value around its `Tanh` node, and the pieces of
//! its multi-head attention that [`super::attention`] matches around each `Softmax`.

use super::index::Index;
use super::{CONTRIB_DOMAIN, Kind, Match};
use onnx_protobuf::NodeProto;

impl<'g> Index<'g> {
    /// `y = 0.5·x·(1 + tanh(0.7978846·(x + 0.044715·x·x·x)))` around the `Tanh` node `ti`, as
    /// [`crate::graphs::gelu_tanh_node`] writes it; with the `Add` of a bias before it folded in.
    pub(super) fn gelu(&self, ti: usize) -> Option<Match> {
        let t = &self.g.node[ti];
        if !t.domain.is_empty() || t.input.len() != 1 {
            return None;
        }
        let (si, s) = self.made_by(&t.input[0], "Mul")?;
        let inner = self.with_scalar(s, 0.797_884_6)?;
        let (ii, inner_n) = self.made_by(inner, "Add")?;
        let [a, b] = inner_n.input.as_slice() else {
            return None;
        };
        // One input of the inner sum is 0.044715·x³ of the other, x.
        let cubic = |x: &str, kx3: &str| -> Option<[usize; 3]> {
            let (ki, k) = self.made_by(kx3, "Mul")?;
            let x3 = self.with_scalar(k, 0.044_715)?;
            let (ci, c) = self.made_by(x3, "Mul")?;
            let (qi, q) = self.made_by(c.input.first()?, "Mul")?;
            let ok = c.input.len() == 2 && c.input[1] == x && q.input.iter().all(|i| i == x);
            ok.then_some([ki, ci, qi])
        };
        let (x, [ki, ci, qi]) = match (cubic(a, b), cubic(b, a)) {
            (Some(c), _) => (a.as_str(), c),
            (None, Some(c)) => (b.as_str(), c),
            (None, None) => return None,
        };
        let (oi, onep) = self.sole_reader(&t.output[0], "Add")?;
        self.with_scalar(onep, 1.0)?;
        let (fi, fin) = self.sole_reader(&onep.output[0], "Mul")?;
        let [fa, fb] = fin.input.as_slice() else {
            return None;
        };
        let hx = if *fa == onep.output[0] { fb } else { fa };
        let (hi, h) = self.made_by(hx, "Mul")?;
        if self.with_scalar(h, 0.5)? != x {
            return None;
        }
        let mut remove = vec![ti, si, ii, ki, ci, qi, oi, fi, hi];
        let chain = [
            s.output[0].as_str(),
            inner,
            &self.g.node[ki].output[0],
            &self.g.node[ci].output[0],
            &self.g.node[qi].output[0],
            &t.output[0],
            &onep.output[0],
            hx,
        ];
        if !chain.iter().all(|v| self.read_only_by(v, &remove)) {
            return None;
        }
        let mut inputs = vec![x.to_owned()];
        if let Some((bias, mm, ai)) = self.bias_of(x)
            && self.read_only_by(x, &remove)
        {
            inputs = vec![mm.to_owned(), bias.to_owned()];
            remove.push(ai);
        }
        let mut node = NodeProto::new();
        node.op_type = "FastGelu".into();
        node.domain = CONTRIB_DOMAIN.into();
        node.name = format!("{}/FastGelu", fin.name);
        node.input = inputs;
        node.output = vec![fin.output[0].clone()];
        Some(Match {
            kind: Kind::Gelu,
            remove,
            at: fi,
            nodes: vec![node],
            initializers: Vec::new(),
        })
    }

    /// `value = Add(mm, bias)` with `mm = MatMul(·, W)`, `W` a constant `[in, out]` and `bias` a
    /// constant of `out` values: `(bias, mm, the Add's index)`.
    pub(super) fn bias_of(&self, value: &str) -> Option<(&'g str, &'g str, usize)> {
        let (ai, add) = self.made_by(value, "Add")?;
        let [a, b] = add.input.as_slice() else {
            return None;
        };
        let (bias, mm) = if self.inits.contains_key(b.as_str()) {
            (b, a)
        } else {
            (a, b)
        };
        let bias_t = self.inits.get(bias.as_str())?;
        let (_, m) = self.made_by(mm, "MatMul")?;
        let w = self.inits.get(m.input.get(1)?.as_str())?;
        let ok = bias_t.dims.len() == 1
            && w.dims.len() == 2
            && bias_t.dims[0] == w.dims[1]
            && self.floats(bias).is_some();
        ok.then_some((bias.as_str(), mm.as_str(), ai))
    }

    /// `Reshape(v, [0, -1, H, dh])` then `Transpose(perm)`, ending at `value`: `(H, dh, v, the
    /// two nodes' indices)`.
    pub(super) fn heads(
        &self,
        value: &str,
        perm: &[i64],
    ) -> Option<(i64, i64, &'g str, [usize; 2])> {
        let (ti, t) = self.made_by(value, "Transpose")?;
        let p = t.attribute.iter().find(|a| a.name == "perm")?;
        if p.ints != perm || t.attribute.len() != 1 {
            return None;
        }
        let (ri, r) = self.made_by(t.input.first()?, "Reshape")?;
        if r.input.len() != 2 || !r.attribute.is_empty() {
            return None;
        }
        let &[0, -1, h, dh] = self.ints(&r.input[1])?.as_slice() else {
            return None;
        };
        if !self.read_only_by(&r.output[0], &[ti]) || h <= 0 || dh <= 0 {
            return None;
        }
        Some((h, dh, r.input[0].as_str(), [ri, ti]))
    }

    /// The softmax's input `Mul(MatMul(q_h, k_hᵀ), scale)`: `(the Mul's index, the Mul, scale,
    /// the MatMul's index, the MatMul)`.
    #[allow(clippy::type_complexity)]
    pub(super) fn scaled_scores(
        &self,
        sm: &NodeProto,
    ) -> Option<(usize, &'g NodeProto, f32, usize, &'g NodeProto)> {
        let (mi, mul) = self.made_by(sm.input.first()?, "Mul")?;
        let [a, b] = mul.input.as_slice() else {
            return None;
        };
        let (scale, scores) = match (self.scalar(a), self.scalar(b)) {
            (None, Some(s)) => (s, a),
            (Some(s), None) => (s, b),
            _ => return None,
        };
        let (qki, qk) = self.made_by(scores, "MatMul")?;
        Some((mi, mul, scale, qki, qk))
    }
}
