//! The two patterns [`super::fuse`] replaces: the exporter's tanh GELU and its multi-head
//! attention, each matched value by value around its `Tanh` or `Softmax` node.

use super::index::Index;
use super::{CONTRIB_DOMAIN, Match};
use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::{AttributeProto, NodeProto, TensorProto};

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
            remove,
            at: fi,
            node,
            initializer: None,
        })
    }

    /// `value = Add(mm, bias)` with `mm = MatMul(·, W)`, `W` a constant `[in, out]` and `bias` a
    /// constant of `out` values: `(bias, mm, the Add's index)`.
    fn bias_of(&self, value: &str) -> Option<(&'g str, &'g str, usize)> {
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
    fn heads(&self, value: &str, perm: &[i64]) -> Option<(i64, i64, &'g str, [usize; 2])> {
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
    fn scaled_scores(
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

    /// Multi-head attention around the `Softmax` node `si`, as the trainer's exporter writes
    /// it: `Reshape(Transpose(softmax(scale·q_h·k_hᵀ)·v_h))` with `q`, `k`, `v` each a
    /// `MatMul` plus a bias.
    pub(super) fn attention(&self, si: usize) -> Option<Match> {
        let sm = &self.g.node[si];
        let axis_ok = sm
            .attribute
            .iter()
            .all(|a| a.name == "axis" && a.i == -1 && a.type_ == AttributeType::INT.into());
        if !sm.domain.is_empty() || sm.attribute.len() != 1 || !axis_ok {
            return None;
        }
        let (mi, mul, scale, qki, qk) = self.scaled_scores(sm)?;
        let (hq, dq, q, qn) = self.heads(qk.input.first()?, &[0, 2, 1, 3])?;
        let (hk, dk, k, kn) = self.heads(qk.input.get(1)?, &[0, 2, 3, 1])?;
        let (pvi, pv) = self.sole_reader(&sm.output[0], "MatMul")?;
        if pv.input.first()? != &sm.output[0] {
            return None;
        }
        let (hv, dv, v, vn) = self.heads(pv.input.get(1)?, &[0, 2, 1, 3])?;
        let (yti, yt) = self.sole_reader(&pv.output[0], "Transpose")?;
        let perm_ok = yt.attribute.len() == 1
            && yt
                .attribute
                .iter()
                .all(|a| a.name == "perm" && a.ints == [0, 2, 1, 3]);
        let (yri, yr) = self.sole_reader(&yt.output[0], "Reshape")?;
        let merged = self.ints(yr.input.get(1)?)?;
        let d = hq * dq;
        let shapes_ok = perm_ok
            && [hk, hv] == [hq, hq]
            && [dk, dv] == [dq, dq]
            && merged == [0, -1, d]
            && yr.attribute.is_empty();
        if !shapes_ok {
            return None;
        }
        let mut remove = vec![si, mi, qki, pvi, yti, yri];
        remove.extend(qn.iter().chain(&kn).chain(&vn));
        let mut mms = Vec::with_capacity(3);
        let mut bias = Vec::with_capacity(3 * d as usize);
        for x in [q, k, v] {
            let (b, mm, ai) = self.bias_of(x)?;
            let b = self.floats(b)?;
            if b.len() != d as usize {
                return None;
            }
            bias.extend(b);
            mms.push(mm.to_owned());
            remove.push(ai);
        }
        let inner = [
            &mul.output[0],
            &qk.output[0],
            &sm.output[0],
            &pv.output[0],
            &yt.output[0],
        ];
        if !inner.iter().all(|v| self.read_only_by(v, &remove))
            || ![q, k, v].iter().all(|x| self.read_only_by(x, &remove))
            || !qn
                .iter()
                .chain(&kn)
                .chain(&vn)
                .all(|&i| self.read_only_by(&self.g.node[i].output[0], &remove))
        {
            return None;
        }
        let (node, init) = attention_node(yr, mms, bias, hq, scale);
        Some(Match {
            remove,
            at: yri,
            node,
            initializer: Some(init),
        })
    }
}

/// The `MultiHeadAttention` node that ends where the merge of the heads `merge` did, over the
/// three projections `mms` and their biases (concatenated, as its `bias` input).
fn attention_node(
    merge: &NodeProto,
    mms: Vec<String>,
    bias: Vec<f32>,
    heads: i64,
    scale: f32,
) -> (NodeProto, TensorProto) {
    let out = merge.output[0].clone();
    let mut init = TensorProto::new();
    init.name = format!("{out}/qkv_bias");
    init.dims = vec![bias.len() as i64];
    init.data_type = DataType::FLOAT as i32;
    init.float_data = bias;
    let mut node = NodeProto::new();
    node.op_type = "MultiHeadAttention".into();
    node.domain = CONTRIB_DOMAIN.into();
    node.name = format!("{}/MultiHeadAttention", merge.name);
    node.input = mms;
    node.input.push(init.name.clone());
    node.output = vec![out];
    node.attribute.push(int_attr("num_heads", heads));
    let mut s = AttributeProto::new();
    s.name = "scale".into();
    s.type_ = AttributeType::FLOAT.into();
    s.f = scale;
    node.attribute.push(s);
    (node, init)
}

fn int_attr(name: &str, v: i64) -> AttributeProto {
    let mut a = AttributeProto::new();
    a.name = name.to_owned();
    a.type_ = AttributeType::INT.into();
    a.i = v;
    a
}
